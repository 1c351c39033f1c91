"""Every policy on the real datasets, every placement replayed through tests/checker.py.

Sizes are kept modest for the 2-core CI machine: WallE (the fast one) gets 2 cut episodes, 5 rs
episodes, 3 BR1 problems and 5 thpack9 problems; the full-scan baselines get fewer. thpack8
(3000 x 2000 x 1000) is not replayed: its voxel grid would not fit in memory.

Per dataset protocol (training/datasets.py): rs stops at the first box that fits nowhere; thpack1
(one container) goes on with the next box; cut and thpack9 open containers as needed. On thpack9
(small containers) the brute-force oracle also confirms that every new container was needed.
"""

from __future__ import annotations

from collections.abc import Callable

import pytest

from service.engine import ContainerSpec, ShipmentState
from service.policies import FirstFit, Policy, WallE, make_policy
from tests.checker import packed_volume, replay
from tests.engine import brute_force as bf
from tests.engine.helpers import as_row, given
from training.datasets import Episode, cut_episodes, rs_episodes, thpack_episodes

POLICIES: dict[str, Callable[[], Policy]] = {
    "first_fit": FirstFit,
    "floor_building": lambda: make_policy("floor_building"),
    "column_building": lambda: make_policy("column_building"),
    "walle": WallE,
    "walle_cells": lambda: WallE(search="cells"),
    "walle_lined_up": lambda: WallE(containers="lined_up"),
}
FAST = {"walle"}
"""Policies that get the larger sample."""


def run_episode(policy: Policy, episode: Episode, support: str = "corners", check_new_containers: bool = False) -> None:
    spec: ContainerSpec = episode.container
    state = ShipmentState(spec, episode.max_containers, support)
    oracle = bf.Oracle((spec.length, spec.width, spec.height), episode.max_containers, support)
    rows, boxes = [], []
    unplaced = 0
    for box in episode.boxes:
        choice = policy.choose(state, box)
        if choice is None:
            unplaced += 1
            if episode.stop_at_first_unplaced:
                break
            continue
        if check_new_containers and choice.container == state.n_open and state.n_open:
            allowed = bf.orientations(box.length, box.width, box.height, box.vertical)
            extents = [e for e in allowed if oracle.fits_empty(e)]
            assert not oracle.candidates(extents, range(oracle.n_open)), f"{episode.name}: container opened needlessly"
        state.place(choice)
        if check_new_containers:
            oracle.apply(*as_row(choice))
        rows.append(as_row(choice))
        boxes.append(given(box))
    grids = replay((spec.length, spec.width, spec.height), rows, support, episode.max_containers, boxes)
    assert len(rows) > 0
    assert len(grids) == state.containers_used
    assert packed_volume(grids) == sum(b.length * b.width * b.height for b in boxes)
    if unplaced:  # a box is left out only when the shipment cannot open another container
        assert state.n_open == episode.max_containers, f"{episode.name}: {unplaced} boxes left, containers to spare"


def sample(policy_name: str, fast: int, slow: int) -> int:
    return fast if policy_name in FAST else slow


@pytest.mark.parametrize("policy_name", list(POLICIES))
def test_cut_episodes_replay(policy_name: str) -> None:
    for episode in cut_episodes(sample(policy_name, 2, 1), seed=11):
        run_episode(POLICIES[policy_name](), episode)


@pytest.mark.parametrize("support", ["corners", "none"])
@pytest.mark.parametrize("policy_name", list(POLICIES))
def test_rs_episodes_replay(policy_name: str, support: str) -> None:
    for episode in rs_episodes(sample(policy_name, 5, 3), seed=12):
        run_episode(POLICIES[policy_name](), episode, support)


@pytest.mark.parametrize("policy_name", list(POLICIES))
def test_br1_problems_replay(policy_name: str) -> None:
    for episode in thpack_episodes(1, problems=sample(policy_name, 3, 1), seed=13):
        run_episode(POLICIES[policy_name](), episode)


@pytest.mark.parametrize("policy_name", list(POLICIES))
def test_thpack9_problems_replay(policy_name: str) -> None:
    for episode in thpack_episodes(9, problems=sample(policy_name, 5, 2), seed=14):
        run_episode(POLICIES[policy_name](), episode, check_new_containers=True)
