"""The model contract's versions: a manifest names its feature set ("features") and candidate policy
("candidates"); models from before those fields (v1 rows over walle_seed's top-K) keep serving exactly
as before, a v2 model serves feature_score's top-K with the longer rows, and a manifest naming
something unknown is refused at load while the other models serve."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from service.engine import Box, ContainerSpec, Placement, ShipmentState
from service.policies import FeatureScore, WallESeed, features
from service.policies.models import DEFAULT_MODELS_DIR, ModelRegistry
from service.policies.packman import PackMan
from training.datasets import cut_episodes, parcel_episodes, rs_episodes
from training.export import export_onnx
from training.qnet import QNet

OLD_MODELS = ("packman-max-v1", "packman-aggregate-v1", "packman-max-v2")
"""The models committed before the manifest fields existed."""


def test_old_manifests_have_no_contract_fields_and_mean_v1_over_walle_seed() -> None:
    for model_id in OLD_MODELS:
        manifest = json.loads((DEFAULT_MODELS_DIR / model_id / "manifest.json").read_text())
        assert "features" not in manifest and "candidates" not in manifest
        assert features.manifest_contract(manifest) == ("v1", "walle_seed")


@pytest.mark.parametrize("model_id", OLD_MODELS)
def test_old_model_serves_the_argmax_of_its_v1_rows_over_walle_seed(model_id: str) -> None:
    """The choice is recomputed here from the ONNX session and the v1 rows of walle_seed's top-K."""
    registry = ModelRegistry.load(DEFAULT_MODELS_DIR)
    policy = PackMan(registry, model_id)
    assert (policy.feature_set, policy.candidates) == ("v1", "walle_seed")
    session, walle = registry.session(model_id), WallESeed()
    ep = next(cut_episodes(1, seed=3))
    state = ShipmentState(ep.container, ep.max_containers)
    for box in ep.boxes[:80]:
        cands = walle.rank(state, box, policy.k)
        rows = features.candidate_features(state, box, cands, policy.reduction, policy.k)
        assert rows.shape[1] == features.N_FEATURES == 1612
        q = session.run([features.OUTPUT_NAME], {features.INPUT_NAME: rows})[0]
        expected = cands[int(np.argmax(q))] if len(cands) > 1 else cands[0]
        assert policy.choose(state, box) == expected
        state.place(expected)


def test_v2_rows_extend_v1_rows_with_the_feature_score_terms() -> None:
    spec = ContainerSpec(120, 80, 150)
    state = ShipmentState(spec, 4)
    fs = FeatureScore()
    ep = next(parcel_episodes(1, seed=5))
    for box in ep.boxes[:30]:
        cands = fs.rank(state, box, 10)
        v1 = features.candidate_features(state, box, cands, "max", 10, "v1")
        v2 = features.candidate_features(state, box, cands, "max", 10, "v2")
        assert v2.shape == (len(cands), features.n_features("v2")) == (len(cands), 1628)
        s_norm = features.EXTRAS.index("stability_norm")
        same = [i for i in range(features.N_FEATURES) if i != 2 * features.VIEW_SIZE + s_norm]
        assert np.array_equal(v1[:, same], v2[:, same])
        extra = {n: features.N_FEATURES + i for i, n in enumerate(features.SCORE_EXTRAS)}
        assert v2[:, extra["score"]] == pytest.approx([p.score for p in cands])
        # the gap to the first-ranked (not the highest: an earlier container outranks any score)
        assert v2[:, extra["score_gap"]] == pytest.approx([p.score - cands[0].score for p in cands], abs=1e-6)
        assert np.all((v2[:, extra["fs_ij"]] >= 0) & (v2[:, extra["fs_ij"]] <= 1))
        # the stability term is the seed's S of each candidate, as walle_seed scores it
        s = features.walle_stability(state, cands)
        assert v2[:, 2 * features.VIEW_SIZE + s_norm] == pytest.approx(
            [si / (spec.height * 2 * (p.dx + p.dy)) for si, p in zip(s, cands, strict=True)], rel=1e-5
        )
        state.place(cands[0])
    walle_cands = WallESeed().rank(state, Box(30, 20, 10), 10)
    assert features.walle_stability(state, walle_cands) == pytest.approx([p.score for p in walle_cands])


def _face_neighbours(a: Placement, b: Placement) -> bool:
    """Independent of features.touches: some unit cell of a and some unit cell of b are 6-neighbours."""
    cells_a = {
        (x, y, z) for x in range(a.x, a.x + a.dx) for y in range(a.y, a.y + a.dy) for z in range(a.z, a.z + a.dz)
    }
    for x in range(b.x, b.x + b.dx):
        for y in range(b.y, b.y + b.dy):
            for z in range(b.z, b.z + b.dz):
                for d in ((1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)):
                    if (x + d[0], y + d[1], z + d[2]) in cells_a:
                        return True
    return False


def test_v3_rows_extend_v2_rows_with_the_last_four_placements() -> None:
    spec = ContainerSpec(10, 10, 10)
    state = ShipmentState(spec, 2)
    fs = FeatureScore()
    ep = next(rs_episodes(1, seed=7))
    width = len(features.HISTORY_TERMS)
    start = features.n_features("v2")
    touched = 0
    for n, box in enumerate(ep.boxes[:40]):
        cands = fs.rank(state, box, 10)
        if not cands:
            break
        v2 = features.candidate_features(state, box, cands, "max", 10, "v2")
        v3 = features.candidate_features(state, box, cands, "max", 10, "v3")
        assert v3.shape == (len(cands), features.n_features("v3")) == (len(cands), 1660)
        assert np.array_equal(v3[:, :start], v2)
        for j in range(features.HISTORY):
            block = v3[:, start + j * width : start + (j + 1) * width]
            if j >= n:  # fewer placements so far: the frame is absent, all zero
                assert not block.any()
                continue
            q = state.placements[-1 - j]
            expected = [1, (q.container * spec.length + q.x) / (2 * spec.length), q.y / 10, q.z / 10, q.dx / 10,
                        q.dy / 10, q.dz / 10]
            assert block[:, :-1] == pytest.approx(np.tile(expected, (len(cands), 1)), abs=1e-6)
            assert list(block[:, -1]) == [float(_face_neighbours(p, q) and p.container == q.container) for p in cands]
            touched += int(block[:, -1].sum())
        state.place(cands[0])
    assert touched > 0


def _models_with(tmp_path: Path, manifests: dict[str, dict[str, object]], n_features: int) -> Path:
    models = tmp_path / "models"
    torch.manual_seed(0)
    net = QNet(n_features, (8,)).eval()
    for model_id, extra in manifests.items():
        folder = models / model_id
        export_onnx(net, folder / "model.onnx")
        from service.policies.models import sha256_of

        manifest = {"name": model_id, "version": "v1", "file": "model.onnx", "k": 10, "reduction": "max", **extra}
        manifest["sha256"] = sha256_of(folder / "model.onnx")
        (folder / "manifest.json").write_text(json.dumps(manifest))
    (models / "registry.json").write_text(json.dumps({"default": next(iter(manifests)), "models": list(manifests)}))
    return models


V2 = {"features": "v2", "candidates": "feature_score"}
"""The contract of a feature_score model with v2 rows (1628 wide)."""


def _v2_models(tmp_path: Path, manifests: dict[str, dict[str, object]]) -> ModelRegistry:
    """The registry of untrained v2 models over feature_score, each with its own extra manifest fields."""
    return ModelRegistry.load(_models_with(tmp_path, {m: {**V2, **extra} for m, extra in manifests.items()}, 1628))


def test_v2_model_serves_feature_score_candidates(tmp_path: Path) -> None:
    models = _models_with(tmp_path, {"m-v2": {"features": "v2", "candidates": "feature_score"}}, 1628)
    registry = ModelRegistry.load(models)
    assert registry.ready
    policy = PackMan(registry, "m-v2")
    fs = FeatureScore()
    ep = next(cut_episodes(1, seed=4))
    state = ShipmentState(ep.container, ep.max_containers)
    for box in ep.boxes[:60]:
        p = policy.choose(state, box)
        assert p in fs.rank(state, box, 10)
        assert policy.searches(state, box) == fs.searches(state, box) == "cells"  # its candidates' search (planners)
        state.place(p)  # type: ignore[arg-type]
    assert PackMan(ModelRegistry.load(DEFAULT_MODELS_DIR), "packman-max-v1").searches(state, Box(5, 5, 5)) is None


def test_v3_model_serves_feature_score_candidates(tmp_path: Path) -> None:
    v3 = {"features": "v3", "candidates": "feature_score"}
    registry = ModelRegistry.load(_models_with(tmp_path, {"m-v3": v3}, 1660))
    assert registry.ready
    policy = PackMan(registry, "m-v3")
    assert policy.feature_set == "v3"
    fs, session = FeatureScore(), registry.session("m-v3")
    ep = next(cut_episodes(1, seed=4))
    state = ShipmentState(ep.container, ep.max_containers)
    for box in ep.boxes[:60]:
        cands = fs.rank(state, box, 10)
        q = session.run([features.OUTPUT_NAME], {features.INPUT_NAME: features.candidate_features(
            state, box, cands, policy.reduction, 10, "v3")})[0]
        p = policy.choose(state, box)
        assert p == cands[features.pick(q)]
        state.place(p)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    "extra, n_features, message",
    [
        ({"features": "v4"}, 1628, "features"),
        ({"features": "v3", "candidates": "feature_score"}, 1628, "shape"),  # v3 rows, a v2-wide network
        ({"features": "v2", "candidates": "oracle"}, 1628, "candidates"),
        ({"features": "v2", "candidates": "feature_score"}, 1612, "shape"),  # v2 rows, a v1-wide network
        ({}, 1628, "shape"),  # no field: v1 rows, a v2-wide network
    ],
)
def test_manifest_contract_mismatch_is_refused_at_load(
    tmp_path: Path, extra: dict[str, object], n_features: int, message: str
) -> None:
    models = _models_with(tmp_path, {"bad": extra}, n_features)
    shutil.copytree(DEFAULT_MODELS_DIR / "packman-max-v1", models / "packman-max-v1")
    (models / "registry.json").write_text(json.dumps({"default": "bad", "models": ["bad", "packman-max-v1"]}))
    registry = ModelRegistry.load(models)
    status = {s.id: s for s in registry.statuses()}
    assert not status["bad"].ok and message in (status["bad"].error or "")
    assert status["packman-max-v1"].ok


def test_pick_keeps_the_first_candidate_unless_beaten_by_more_than_the_threshold() -> None:
    q = np.array([0.10, 0.13, 0.12], dtype=np.float32)
    assert features.pick(q) == 1 == int(np.argmax(q))
    assert features.pick(q, 0.02) == 1 and features.pick(q, 0.05) == 0
    assert features.pick(np.array([0.2, 0.2, 0.1], dtype=np.float32)) == 0  # a tie goes to the better rank


def test_min_advantage_from_the_manifest(tmp_path: Path) -> None:
    registry = _v2_models(tmp_path, {"sure": {"min_advantage": 1e9}, "free": {}})
    sure, free = PackMan(registry, "sure"), PackMan(registry, "free")
    assert (sure.min_advantage, free.min_advantage) == (1e9, 0.0)
    fs = FeatureScore()
    ep = next(cut_episodes(1, seed=4))
    state = ShipmentState(ep.container, ep.max_containers)
    differs = 0
    for box in ep.boxes[:80]:
        assert sure.choose(state, box) == fs.choose(state, box)  # never beaten by 1e9: the heuristic's
        p = free.choose(state, box)
        differs += p != fs.choose(state, box)
        state.place(p)  # type: ignore[arg-type]
    assert differs > 0  # the untrained network does disagree, so the threshold is what made them equal


def test_the_fixed_up_threshold_applies_to_boxes_that_keep_one_side_up(tmp_path: Path) -> None:
    registry = _v2_models(tmp_path, {"gated": {"min_advantage_fixed_up": 1e9}, "free": {}})
    gated, free = PackMan(registry, "gated"), PackMan(registry, "free")
    assert (gated.min_advantage, gated.min_advantage_fixed_up, free.min_advantage_fixed_up) == (0.0, 1e9, None)
    fs = FeatureScore()
    ep = next(parcel_episodes(1, seed=6))  # 30 % this side up
    state = ShipmentState(ep.container, ep.max_containers)
    overruled = {True: 0, False: 0}  # boxes where the untrained network overrules feature_score, by keeps_up
    for box in ep.boxes[:120]:
        heuristic, p = fs.choose(state, box), free.choose(state, box)
        if features.keeps_up(box):
            assert gated.choose(state, box) == heuristic  # never beaten by 1e9
        else:
            assert gated.choose(state, box) == p  # the model's own threshold (0): the argmax
        overruled[features.keeps_up(box)] += p != heuristic
        state.place(p)  # type: ignore[arg-type]
    assert overruled[True] > 0 and overruled[False] > 0  # so the threshold is what made them equal


@pytest.mark.parametrize("bad", [-0.1, float("nan"), "high", True])
def test_a_manifest_threshold_not_a_number_at_least_zero_is_refused_at_load(tmp_path: Path, bad: object) -> None:
    registry = _v2_models(tmp_path, {"bad": {"min_advantage_fixed_up": bad}, "good": {"min_advantage": 0.3}})
    status = {s.id: s for s in registry.statuses()}
    assert not status["bad"].ok and "min_advantage_fixed_up" in str(status["bad"].error)
    assert status["good"].ok
