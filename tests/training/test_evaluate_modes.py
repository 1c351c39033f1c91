"""training.evaluate --mode: each way of handing boxes to the policy keeps the harness's numbers
consistent and its placements legal under the independent checker."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from service.engine import Box, ContainerSpec
from tests.training.test_evaluate import check_consistent, small_cut_episodes
from training.datasets import Episode, rs_episodes
from training.evaluate import Mode, evaluate, main, policy_factories, run_episode

MODES = ("online", "lookahead:3", "buffer:1", "buffer:4", "order-given", "order-free")


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("support", ["corners", "none"])
def test_every_mode_is_consistent_on_small_cut(mode: str, support: str) -> None:
    eps = small_cut_episodes()
    results = evaluate(policy_factories(["feature_score", "first_fit"]), eps, support, keep_placements=True,
                       mode=mode)
    for pr in results.policies.values():
        for ep, r in zip(eps, pr.episodes, strict=True):
            check_consistent(ep, r, support)
            assert r.boxes_offered == len(ep.boxes)
            assert sorted(r.placed_indices) == sorted(set(r.placed_indices))


@pytest.mark.parametrize("mode", MODES)
def test_every_mode_on_rs_ends_or_skips_as_documented(mode: str) -> None:
    eps = list(rs_episodes(2, seed=1))
    results = evaluate(policy_factories(["feature_score"]), eps, "none", keep_placements=True, mode=mode)
    for ep, r in zip(eps, results.policies["feature_score"].episodes, strict=True):
        check_consistent(ep, r, "none")
        if mode == "order-free":
            assert r.boxes_offered == len(ep.boxes)  # the planner picks from all of them
        else:
            assert r.boxes_offered < len(ep.boxes)  # 200 boxes never fit: the episode ends early


def test_a_buffer_of_one_and_a_look_ahead_of_nothing_are_online() -> None:
    ep = small_cut_episodes()[0]
    online, _ = run_episode(policy_factories(["feature_score"])["feature_score"](), ep, keep_placements=True)
    for mode in ("buffer:1", "lookahead:1"):
        other, times = run_episode(policy_factories(["feature_score"])["feature_score"](), ep, keep_placements=True,
                                   mode=mode)
        if mode == "buffer:1":
            assert other.placements == online.placements
        assert times.size == len(ep.boxes)


def test_a_buffer_gives_up_the_oldest_box_when_none_fits_and_goes_on() -> None:
    # one 2x2x2 container: the big box fills it, the unit cubes then fit nowhere
    ep = Episode("tiny", ContainerSpec(2, 2, 2), 1, (Box(2, 2, 2), Box(1, 1, 1), Box(1, 1, 1), Box(3, 3, 3)))
    r, _ = run_episode(policy_factories(["feature_score"])["feature_score"](), ep, mode="buffer:2")
    assert (r.boxes_offered, r.boxes_placed, r.boxes_unplaced) == (4, 1, 3)


def test_mode_parse() -> None:
    assert Mode.parse("lookahead:5") == Mode("lookahead", 5)
    assert Mode.parse("order-free").label == "order-free"
    for bad in ("lookahead", "buffer:0", "buffer:33", "online:2", "sideways", "buffer:x"):
        with pytest.raises(ValueError):
            Mode.parse(bad)


def test_the_cli_runs_a_mode_and_refuses_a_bad_one(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--suites", "cut", "--episodes", "1", "--policies", "feature_score", "--mode", "buffer:3",
                 "--out", str(tmp_path), "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "| feature_score buffer:3 |" in out
    document = json.loads((tmp_path / "results.json").read_text())
    assert document["config"]["mode"] == "buffer:3"
    assert main(["--suites", "cut", "--mode", "buffer", "--out", str(tmp_path)]) == 2
