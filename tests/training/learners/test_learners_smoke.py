"""A few-step run of each learner (seconds): the run folder has its CSV log, learning curve and model,
and the model, served as a policy, packs a small episode legally (the replay checker); compare.py reads
the run folders and prints the table."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from service import planning
from service.engine import Box, ContainerSpec, Placement, ShipmentState, Support
from service.policies import FeatureScore
from tests.checker import replay
from tests.engine.helpers import as_row
from training.datasets import Episode, cut_episodes
from training.env import PositionRules
from training.learners import cloning, compare, hierarchical, policy_gradient, stability_net
from training.learners.common import play

SMALL = ContainerSpec(20, 15, 15)


def small_episode() -> Episode:
    return next(cut_episodes(1, seed=1, n_containers=2, container=SMALL, max_containers=4, min_side=3, max_side=8))


def check_run(folder: Path) -> list[dict[str, str]]:
    for name in ("log.csv", "learning_curve.png", "best.pt", "last.pt", "args.json", "summary.json"):
        assert (folder / name).is_file(), name
    with (folder / "log.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert rows
    return rows


def check_legal(policy: object) -> None:
    ep = small_episode()
    state = play(policy, ep, Support.CORNERS)
    assert state.boxes_placed > 0
    placed = [p for p in state.placements]
    shapes = {(p.dx, p.dy, p.dz) for p in placed}
    assert all(any(s in {(o.dx, o.dy, o.dz) for o in b.orientations} for b in ep.boxes) for s in shapes)
    replay((20, 15, 15), [as_row(p) for p in placed], "corners", 4)


def test_stability_net_smoke(tmp_path: Path) -> None:
    args = stability_net.Args(head="regression", steps=3, eval_every=3, cut_episodes=1, br_episodes=1,
                              samples_per_episode=2, val_episodes=1, channels=(4, 4), batch=2, out=str(tmp_path))
    rows = check_run(stability_net.train(args))
    assert 0.0 <= float(rows[-1]["cut_recall10"]) <= 1.0
    policy = stability_net.policy_from(tmp_path / "best.pt", m=4)
    check_legal(policy)
    assert policy.decisions > 0


@pytest.mark.parametrize("algo", ["sac", "ddpg"])
def test_policy_gradient_smoke(tmp_path: Path, algo: str) -> None:
    args = policy_gradient.Args(algo=algo, steps=40, warmup=10, batch=8, eval_every=30, val_episodes=1,
                                hidden=(16, 16), snap=5, out=str(tmp_path))
    rows = check_run(policy_gradient.train(args))
    assert {"fill", "feasible_try_rate", "discarded"} <= set(rows[0])
    policy = policy_gradient.policy_from(tmp_path / "best.pt", PositionRules("retry", 3, 5), algo)
    check_legal(policy)
    assert policy.tally.decisions > 0 and policy.tally.tries >= policy.tally.decisions


def test_hierarchical_smoke(tmp_path: Path) -> None:
    run = tmp_path / "hierarchical-seed"
    args = hierarchical.Args(steps=40, warmup=10, batch=8, eval_every=30, val_episodes=1, hidden=(16,), out=str(run))
    check_run(hierarchical.train(args))
    policy = hierarchical.policy_from(run / "best.pt")
    check_legal(policy)
    # compare.py finds the run folder, evaluates it beside a reference, and writes the table
    out = tmp_path / "compare"
    code = compare.main(["--runs", str(tmp_path), "--learners", "hierarchical:seed,sac", "--references", "walle",
                         "--suites", "rs_corners", "--count", "2", "--validation", "0", "--out", str(out)])
    assert code == 0
    table = (out / "table.md").read_text()
    assert "| hierarchical:seed |" in table and "| walle |" in table and "| sac |" not in table


@pytest.mark.parametrize("frames", [1, 4])
def test_cloning_smoke(tmp_path: Path, frames: int) -> None:
    args = cloning.Args(expert="perfect", frames=frames, steps=4, eval_every=2, episodes=1, val_episodes=1, batch=8,
                        out=str(tmp_path))
    rows = check_run(cloning.train(args))
    assert 0.0 <= float(rows[-1]["val_feasible"]) <= 1.0
    for correction in (False, True):
        policy = cloning.policy_from(tmp_path / "best.pt", correction, "bc")
        check_legal(policy)
        if not correction:
            assert policy.tally.fallback == 0 and policy.tally.snapped == 0


def test_planner_demonstration_records_the_planners_own_choices() -> None:
    ep = small_episode()
    rows = cloning.planner_demo(ep, 1, keep=True)
    placements = [r[3][3] for r in rows]
    state = ShipmentState(ep.container, ep.max_containers)
    for n, box in enumerate(ep.boxes):
        p = planning.lookahead(FeatureScore(), state, box, ep.boxes[n + 1 : n + 6])
        if p is not None:
            state.place(p)
    assert placements == state.placements
    replay((20, 15, 15), [as_row(p) for p in placements], "corners", 4)


def test_clone_frames_are_the_container_history() -> None:
    state = ShipmentState(SMALL, 2)
    state.place(Placement(0, 0, 0, 0, 5, 5, 5))
    state.place(Placement(0, 5, 0, 0, 5, 5, 3))
    frames = cloning.frames_of(state, 0, 4)
    assert [int(f.sum()) for f in frames] == [0, 0, 125, 125 + 75]
    x = cloning.clone_input(state, 0, Box(2, 3, 4), 4)
    assert x.shape == (4 * cloning.GRID[0] * cloning.GRID[1] + cloning.SLOTS + 9,)
    assert list(x[-9:-3]) == pytest.approx([5 / 20, 5 / 15, 3 / 15, 5 / 20, 5 / 15, 5 / 15])  # newest first
