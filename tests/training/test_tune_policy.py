"""Heuristic tuning: it never sees reported data or evaluation seeds, its objective is what the
docstring says, WallE's tuned weights map back to its alphas, and a smoke run writes its record."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from service.engine import kernels
from service.policies import FeatureScore, WallE
from service.policies.scored import RERANK_TERMS
from service.policies.walle import FREE_TERMS, free_weights
from training.seeds import TRAIN_SEED_MIN, TUNING_SEED, SeedOverlap
from training.tune_policy import (
    TERMS,
    TUNING_SUITES,
    TuningSuite,
    _policy,
    main,
    objective,
    parse_grid,
    tuning_episodes,
)


def test_tuning_refuses_evaluation_seeds_and_reported_data() -> None:
    assert TUNING_SEED >= TRAIN_SEED_MIN
    with pytest.raises(SeedOverlap, match="tuning seeds"):
        tuning_episodes(TUNING_SUITES[0], 0)
    for dataset in ("br1", "imm", "thpack9"):
        with pytest.raises(SeedOverlap, match="reported data"):
            tuning_episodes(TuningSuite("x", dataset, 1, TUNING_SUITES[0].support, 1.0), TUNING_SEED)
    generated = {"cut", "rs", "rs-upright", "parcels", "br-like", "imm-like", "imm-tiling"}
    assert {s.dataset for s in TUNING_SUITES} <= generated


def test_objective_is_the_weighted_mean_less_the_shortfalls() -> None:
    fills = {s.name: 50.0 for s in TUNING_SUITES}
    refs = {s.name: 40.0 for s in TUNING_SUITES}
    assert objective(fills, refs) == pytest.approx(50.0)
    refs["parcels"] = 53.0  # 3 points short on one suite
    assert objective(fills, refs) == pytest.approx(47.0)
    fills["br_like"] = 64.0  # br_like counts three times in the mean: +14 * 3 / 10
    assert objective(fills, refs) == pytest.approx(47.0 + 14 * 3 / 10)


def test_tuned_weights_become_policies() -> None:
    assert (*kernels.FEATURES, *RERANK_TERMS) == TERMS
    w = tuple(float(i) / 10 for i in range(len(TERMS)))
    fs = _policy(("feature_score", w))
    assert isinstance(fs, FeatureScore) and fs.score_weights == w[: kernels.N_FEATURES]
    assert [fs.weights[t] for t in RERANK_TERMS] == list(w[kernels.N_FEATURES :])
    walle_w = (*free_weights((0.5, 0.25, 2.0, 0.125, 4.0)), *(0.0 for _ in RERANK_TERMS))
    walle = _policy(("walle", walle_w))
    assert isinstance(walle, WallE) and walle.alphas == (0.5, 0.25, 2.0, 0.125, 4.0)
    assert {kernels.FEATURES[i] for i, v in enumerate(walle.score_weights) if v} == set(FREE_TERMS)


def test_a_smoke_run_writes_its_record(tmp_path: Path) -> None:
    out = tmp_path / "tune.json"
    rc = main(["--quick", "--iterations", "1", "--population", "2", "--elite", "1", "--jobs", "1", "--out", str(out)])
    assert rc == 0
    record = json.loads(out.read_text())
    assert set(record["weights"]) == set(TERMS) - {"ij"}
    assert set(record["references"]) == {"dbl", "hm", "first_fit", "column_building", "walle_seed"}
    assert record["history"][0]["iteration"] == 0
    best = record["best_reference"]
    assert all(best[s.name] == max(r[s.name] for r in record["references"].values()) for s in TUNING_SUITES)


def test_parse_grid_is_every_combination_in_listed_order() -> None:
    assert parse_grid(["dead_top=0,1", "dead_side=0.5,2"]) == [
        {"dead_top": 0.0, "dead_side": 0.5}, {"dead_top": 0.0, "dead_side": 2.0},
        {"dead_top": 1.0, "dead_side": 0.5}, {"dead_top": 1.0, "dead_side": 2.0},
    ]
    for bad in (["dead_top"], ["nope=1"], ["dead_top=a"], ["repeated.dead_top=1"], ["repeated.nope=1"]):
        with pytest.raises(ValueError):
            parse_grid(bad)
    assert parse_grid(["repeated.g_var=0,0.3"]) == [{"repeated.g_var": 0.0}, {"repeated.g_var": 0.3}]


def test_a_spec_with_offsets_sets_the_repeated_flow_offsets() -> None:
    weights = tuple(FeatureScore().weights.get(t, 0.0) for t in TERMS)
    offsets = tuple(0.5 if n == "x" else 0.0 for n in kernels.FEATURES)
    assert _policy(("feature_score", weights, offsets)).repeated == {"x": 0.5}
    assert _policy(("feature_score", weights)).repeated == FeatureScore().repeated  # the shipped offsets


def test_a_grid_smoke_run_writes_every_point(tmp_path: Path) -> None:
    out = tmp_path / "grid.json"
    assert main(["--quick", "--jobs", "1", "--grid", "dead_top=0,1", "--out", str(out)]) == 0
    record = json.loads(out.read_text())
    assert sorted(p["set"]["dead_top"] for p in record["grid"]) == [0.0, 1.0]
    assert record["grid"][0]["objective"] >= record["grid"][1]["objective"]
    assert main(["--grid", "bogus=1", "--out", str(out)]) == 2


def test_the_shipped_weights_are_the_tuned_records() -> None:
    tuned = Path(__file__).parents[2] / "training/tuned"
    record = json.loads((tuned / "feature_score.json").read_text())
    shipped = FeatureScore().weights
    assert {k: v for k, v in record["weights"].items() if v} == {k: v for k, v in shipped.items()
                                                                  if k not in RERANK_TERMS}
    assert record["args"]["seed"] == str(TUNING_SEED)
    # the re-ranking terms: a grid point of both grid records (two tuning seeds), the others fixed
    for name, seed in (("feature_score_dead.json", TUNING_SEED), ("feature_score_dead_1000.json", 1000)):
        grid = json.loads((tuned / name).read_text())
        assert grid["args"]["seed"] == str(seed) and seed >= TRAIN_SEED_MIN
        assert {t: shipped[t] for t in RERANK_TERMS} in [p["set"] for p in grid["grid"]]
        assert all(grid["base_weights"][k] == v for k, v in shipped.items() if k not in RERANK_TERMS)


def test_the_repeated_flow_offsets_are_the_best_grid_point_over_both_seeds() -> None:
    tuned = Path(__file__).parents[2] / "training/tuned"
    totals: dict[tuple[tuple[str, float], ...], float] = {}
    for seed in (1000, 2000):
        grid = json.loads((tuned / f"feature_score_repeated_{seed}.json").read_text())
        assert grid["args"]["seed"] == str(seed) and seed >= TRAIN_SEED_MIN
        assert {s["name"] for s in grid["suites"]} >= {"imm_like", "imm_tiling", "br_like"}
        for point in grid["grid"]:
            offsets = grid["base_repeated"] | {t.removeprefix("repeated."): v for t, v in point["set"].items()}
            key = tuple(sorted((t, v) for t, v in offsets.items() if v))
            totals[key] = totals.get(key, 0.0) + point["objective"]
    assert len(totals) == 4  # every point of the 2 x 2 grid at both seeds
    best = max(totals, key=lambda k: totals[k])
    assert dict(best) == FeatureScore().repeated


def test_walles_free_alphas_are_the_tuned_record() -> None:
    record = json.loads((Path(__file__).parents[2] / "training/tuned/walle.json").read_text())
    assert free_weights(WallE().alphas) == pytest.approx(
        [record["weights"].get(n, 0.0) for n in kernels.FEATURES], abs=1e-12
    )
    assert record["args"]["policy"] == "walle"
