"""PackMan's state reduction against a plain numpy reference, and the serving policy with the
committed default model: every placement replayed through tests/checker.py, every choice one of
WallE's top-K."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from service.engine import Box, ContainerSpec, ShipmentState
from service.policies import WallESeed, features
from service.policies.models import DEFAULT_MODELS_DIR, ModelRegistry
from service.policies.packman import CANDIDATE_POLICIES, PackMan, candidate_policy
from tests.checker import replay
from tests.engine.helpers import as_row, given, replayed
from training.datasets import cut_episodes, episodes, thpack_episodes


def lined_up(state: ShipmentState) -> np.ndarray:
    """(C*L, W) heights of all max_containers containers one after another (unopened: zeros)."""
    spec = state.container
    full = np.zeros((state.max_containers, spec.length, spec.width), dtype=np.int64)
    full[: state.n_open] = state.heights[: state.n_open]
    return full.reshape(state.max_containers * spec.length, spec.width)


def reference_reduce(view: np.ndarray, height: int, reduction: str) -> np.ndarray:
    """The reduction written again with numpy: blocks [floor(i n/m), ceil((i+1) n/m))."""
    n_u, n_v = view.shape
    rows, cols = features.GRID
    out = np.zeros(features.GRID)
    for r in range(rows):
        v0, v1 = (r * n_v) // rows, -(-((r + 1) * n_v) // rows)
        for q in range(cols):
            u0, u1 = (q * n_u) // cols, -(-((q + 1) * n_u) // cols)
            block = view[u0:u1, v0:v1] / height
            if reduction == "max":
                out[r, q] = block.max()
            else:
                span = block.max() - block.min()
                out[r, q] = 0.0 if span == 0 else (block.mean() - block.min()) / span
    return out


def play(state: ShipmentState, boxes: list[Box], k: int = 10, pick: int = 3) -> None:
    """Place boxes taking WallE's candidate number `pick` (or the last one), to get rough surfaces."""
    walle = WallESeed()
    for box in boxes:
        cands = walle.rank(state, box, k)
        if cands:
            state.place(cands[min(pick, len(cands) - 1)])


@pytest.mark.parametrize("n, m", [(1280, 160), (45, 5), (587, 160), (233, 5), (10, 160), (3, 5), (161, 160)])
def test_block_edges_cover_every_cell(n: int, m: int) -> None:
    start, end = features.block_edges(n, m)
    assert start[0] == 0 and end[-1] == n
    assert np.all(end > start)  # no empty block, even when n < m
    assert np.all(start[1:] <= end[:-1])  # consecutive blocks leave no gap
    if n % m == 0:
        assert np.all(end - start == n // m)  # the seed's exact 8 x 9 blocks


@pytest.mark.parametrize("reduction", features.REDUCTIONS)
@pytest.mark.parametrize("spec, max_containers", [(ContainerSpec(80, 45, 45), 16), (ContainerSpec(23, 7, 9), 3)])
def test_reduction_matches_reference_and_projection_matches_recompute(
    reduction: features.Reduction, spec: ContainerSpec, max_containers: int
) -> None:
    small = spec.length < 80
    ep = next(
        cut_episodes(
            1,
            seed=7,
            n_containers=2,
            container=spec,
            max_containers=max_containers,
            min_side=2 if small else 5,
            max_side=5 if small else 25,
        )
    )
    state = ShipmentState(spec, max_containers)
    play(state, list(ep.boxes[: len(ep.boxes) // 2]))
    assert state.n_open >= 1
    current = features.reduce_view(state, reduction)
    np.testing.assert_allclose(current, reference_reduce(lined_up(state), spec.height, reduction), atol=1e-6)
    box = ep.boxes[len(ep.boxes) // 2]
    cands = WallESeed().rank(state, box, 10)
    assert cands
    rows = features.candidate_features(state, box, cands, reduction)
    assert rows.shape == (len(cands), features.N_FEATURES) and rows.dtype == np.float32
    for row, p in zip(rows, cands, strict=True):
        after = replayed(state.container, state.max_containers, state.support, [*state.placements, p])
        expected = reference_reduce(lined_up(after), spec.height, reduction)
        np.testing.assert_allclose(row[: features.VIEW_SIZE], current.ravel(), atol=0)
        np.testing.assert_allclose(row[features.VIEW_SIZE : 2 * features.VIEW_SIZE], expected.ravel(), atol=1e-6)


def test_aggregate_of_a_flat_block_is_zero_and_max_of_empty_is_zero() -> None:
    state = ShipmentState(ContainerSpec(80, 45, 45), 16)
    assert np.all(features.reduce_view(state, "aggregate") == 0)
    assert np.all(features.reduce_view(state, "max") == 0)


def test_extras_are_documented_ratios() -> None:
    spec = ContainerSpec(80, 45, 45)
    state = ShipmentState(spec, 16)
    box = Box(10, 20, 30)
    cands = WallESeed().rank(state, box, 10)
    ex = features.extras(state, box, cands, 10)
    names = {n: i for i, n in enumerate(features.EXTRAS)}
    p = cands[0]
    assert ex[0, names["dx_over_L"]] == pytest.approx(p.dx / 80)
    assert ex[0, names["dz_over_H"]] == pytest.approx(p.dz / 45)
    assert ex[0, names["opens_new"]] == 1.0  # nothing open yet: the first box opens container 0
    assert ex[0, names["box_volume_ratio"]] == pytest.approx(6000 / spec.volume)
    assert [ex[i, names["rank_over_K"]] for i in range(len(cands))] == pytest.approx(
        [i / 10 for i in range(len(cands))]
    )


def test_reduction_is_refused_when_unknown() -> None:
    with pytest.raises(ValueError, match="reduction"):
        features.check_reduction("mean")


# -- serving with the committed model ---------------------------------------------------------------


@pytest.fixture(scope="module")
def registry() -> ModelRegistry:
    reg = ModelRegistry.load(DEFAULT_MODELS_DIR, threads=1)
    assert reg.default is not None, "models/registry.json must name a default model"
    assert reg.ready, [s.public() for s in reg.statuses()]
    return reg


COMMITTED = json.loads((DEFAULT_MODELS_DIR / "registry.json").read_text())["models"]
"""Every committed model id (the default and the others, e.g. packman-max-v2 with K = 20)."""


@pytest.mark.parametrize("model_id", COMMITTED)
def test_committed_model_places_a_cut_episode_legally(registry: ModelRegistry, model_id: str) -> None:
    policy = PackMan(registry, registry.resolve(model_id))
    manifest = json.loads((Path(registry.models_dir) / model_id / "manifest.json").read_text())
    assert policy.k == manifest["k"] and policy.reduction == manifest["reduction"]
    ranker = candidate_policy(manifest.get("candidates", "walle_seed"))
    ep = next(cut_episodes(1, seed=0))
    state = ShipmentState(ep.container, ep.max_containers)
    for box in ep.boxes:
        top_k = ranker.rank(state, box, policy.k)
        p = policy.choose(state, box)
        assert p is not None  # 16 containers always take a 10-container cut episode
        assert p in top_k
        state.place(p)
    assert state.boxes_placed == len(ep.boxes)
    replay(
        (ep.container.length, ep.container.width, ep.container.height),
        [as_row(p) for p in state.placements],
        "corners",
        ep.max_containers,
        [given(b) for b in ep.boxes],
    )


@pytest.mark.parametrize("model_id", COMMITTED)
def test_rank_puts_the_choice_first_then_the_candidates_by_q(registry: ModelRegistry, model_id: str) -> None:
    policy = PackMan(registry, registry.resolve(model_id))
    ranker = candidate_policy(policy.candidates)
    ep = next(cut_episodes(1, seed=3))
    state = ShipmentState(ep.container, ep.max_containers)
    for box in ep.boxes[:40]:
        top_k = ranker.rank(state, box, policy.k)
        ranked = policy.rank(state, box, policy.k + 2)
        chosen = policy.choose(state, box)
        assert chosen is not None and ranked[0] == chosen
        assert sorted(map(repr, ranked[: len(top_k)])) == sorted(map(repr, top_k))  # the same K, reordered
        assert ranked[len(top_k) :] == ranker.rank(state, box, policy.k + 2)[len(top_k) :]
        if len(top_k) > 2:
            q = policy.q_values(features.candidate_features(
                state, box, top_k, policy.reduction, policy.k, policy.feature_set))
            by_q = [float(q[top_k.index(p)]) for p in ranked[1 : len(top_k)]]
            assert by_q == sorted(by_q, reverse=True)
        state.place(chosen)


def test_packman_keeps_payload_and_loads(registry: ModelRegistry) -> None:
    """Its candidates come from the constrained ranking: weighted parcels replay with their loads."""
    policy = PackMan(registry, registry.resolve(None))
    (ep,) = episodes("parcels-weighted", 1)
    state = ShipmentState(ep.container, ep.max_containers)
    placed = []
    for box in ep.boxes[:120]:
        p = policy.choose(state, box)
        if p is not None:
            state.place(p, box)
            placed.append(box)
    assert len(placed) > 100
    replay(
        (ep.container.length, ep.container.width, ep.container.height),
        [as_row(p) for p in state.placements],
        "corners",
        ep.max_containers,
        [given(b) for b in placed],
        max_weight=ep.container.max_weight,
    )


def test_packman_serves_container_types(registry: ModelRegistry) -> None:
    """Each container searched at its own type's size; the checker replays every container at it."""
    policy = PackMan(registry, registry.resolve(None))
    (ep,) = episodes("parcels-types", 1)
    state = ShipmentState(ep.container, ep.max_containers, types=ep.types)
    for box in ep.boxes[:100]:
        p = policy.choose(state, box)
        assert p is not None
        state.place(p, box)
    kinds = [(t.length, t.width, t.height, t.max_weight) for t in (state.types[k] for k in state.kinds)]
    replay((0, 0, 0), [as_row(p) for p in state.placements], "corners", ep.max_containers,
           [given(b) for b in ep.boxes[:100]], kinds=kinds)


@pytest.mark.parametrize("model_id", COMMITTED)
def test_committed_model_serves_another_container_size(registry: ModelRegistry, model_id: str) -> None:
    # BR1's 587 x 233 x 220 single container, never seen in training: the pooling adapts
    policy = PackMan(registry, registry.resolve(model_id))
    ep = next(thpack_episodes(1, problems=1))
    state = ShipmentState(ep.container, ep.max_containers)
    placed_boxes = []
    for box in ep.boxes:
        p = policy.choose(state, box)
        if p is not None:
            state.place(p)
            placed_boxes.append(box)
    assert state.boxes_placed > 0
    replay((587, 233, 220), [as_row(p) for p in state.placements], "corners", 1, [given(b) for b in placed_boxes])


def test_no_candidate_gives_none(registry: ModelRegistry) -> None:
    policy = PackMan(registry, registry.resolve(None))
    state = ShipmentState(ContainerSpec(10, 10, 10), 1)
    state.place(WallESeed().choose(state, Box(10, 10, 10)))  # type: ignore[arg-type]
    assert policy.choose(state, Box(1, 1, 1)) is None


class FakeInput:
    def __init__(self, name: str, shape: list[Any], type_: str = "tensor(float)"):
        self.name, self.shape, self.type = name, shape, type_


class FakeSession:
    def __init__(self, inputs: list[FakeInput]):
        self._inputs = inputs

    def get_inputs(self) -> list[FakeInput]:
        return self._inputs


@pytest.mark.parametrize(
    "inputs, message",
    [
        ([FakeInput("x", ["K", features.N_FEATURES])], "inputs are"),
        ([FakeInput(features.INPUT_NAME, ["K", features.N_FEATURES - 1])], "shape"),
        ([FakeInput(features.INPUT_NAME, [10, features.N_FEATURES])], "shape"),
        ([FakeInput(features.INPUT_NAME, ["K", features.N_FEATURES], "tensor(double)")], "type"),
        ([FakeInput(features.INPUT_NAME, ["K", features.N_FEATURES]), FakeInput("y", [1])], "inputs are"),
    ],
)
def test_session_inputs_are_checked(inputs: list[FakeInput], message: str) -> None:
    with pytest.raises(features.ModelMismatch, match=message):
        features.check_session_inputs(FakeSession(inputs))


@pytest.mark.parametrize("model_id", COMMITTED)
def test_committed_model_session_passes_the_check(registry: ModelRegistry, model_id: str) -> None:
    manifest = json.loads((Path(registry.models_dir) / model_id / "manifest.json").read_text())
    feature_set, _ = features.manifest_contract(manifest)
    features.check_session_inputs(registry.session(model_id), feature_set)
    assert manifest["reduction"] in features.REDUCTIONS
    assert manifest["n_features"] == features.n_features(feature_set)


def test_the_candidates_a_manifest_may_name_are_the_policies_packman_builds() -> None:
    # features.CANDIDATES (what a manifest is checked against) and packman's builders are two lists: one order
    assert tuple(CANDIDATE_POLICIES) == features.CANDIDATES
    for name in features.CANDIDATES:
        assert candidate_policy(name).name == name
