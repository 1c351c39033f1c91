"""The misfit caches. "Fits no open container" (ShipmentState.known_unfit): a repeated misfit skips the
full search, and any placement forgets it, since a placement can level a surface for a box that did not
fit. Per container (unfit_skip): a container a search found full for some extents is skipped by the next
search of them, in the state and its copies, until its own content changes."""

from __future__ import annotations

import random

import numpy as np
import pytest

from service import planning
from service.engine import Box, ContainerSpec, Placement, ShipmentState, kernels
from service.engine.shipment import SEARCH_CELLS, SEARCH_POINTS
from service.policies import HEURISTICS, FeatureScore, WallE, make_policy
from service.policies.base import Policy

POLICIES: list[tuple[str, Policy]] = [(name, make_policy(name)) for name in HEURISTICS] + [
    ("walle:cells", WallE(search="cells"))
]
LONG = Box(3, 1, 1, frozenset({"height"}))  # only extent (3, 1, 1) fits a 3 x 1 floor


def _bumpy() -> ShipmentState:
    """One 3 x 1 x 2 container with heights [0, 1, 0]: LONG's corners are level, its middle is not."""
    state = ShipmentState(ContainerSpec(3, 1, 2), max_containers=1, support="corners")
    state.place(Placement(0, 1, 0, 0, 1, 1, 1))
    return state


@pytest.mark.parametrize(("name", "policy"), POLICIES, ids=[n for n, _ in POLICIES])
def test_misfit_is_remembered_then_forgotten_after_a_placement(name: str, policy: Policy) -> None:
    state = _bumpy()
    assert policy.choose(state, LONG) is None
    assert state.known_unfit(state.fitting_extents(LONG)[0])
    assert policy.choose(state, LONG) is None  # answered from the cache, same answer
    state.place(Placement(0, 0, 0, 0, 1, 1, 1))
    assert not state.known_unfit(state.fitting_extents(LONG)[0])
    assert policy.choose(state, LONG) is None  # heights [1, 1, 0]: still not level
    state.place(Placement(0, 2, 0, 0, 1, 1, 1))
    chosen = policy.choose(state, LONG)  # heights [1, 1, 1]: now it fits on top
    assert chosen is not None and (chosen.container, chosen.x, chosen.z, chosen.dx) == (0, 0, 1, 3)

CUBE = Box(2, 2, 2)


def _one_full_one_empty() -> ShipmentState:
    """Two 3 x 3 x 2 containers: 0 holds a 3 x 3 x 1 slab and has no room for CUBE, 1 a unit box beside
    room for it."""
    state = ShipmentState(ContainerSpec(3, 3, 2), max_containers=3, support="corners")
    state.place(Placement(0, 0, 0, 0, 3, 3, 1))
    state.place(Placement(1, 0, 0, 0, 1, 1, 1))
    return state


def test_a_container_found_full_is_skipped_until_its_content_changes() -> None:
    state = _one_full_one_empty()
    ext = state.fitting_extents(CUBE)[0]
    chosen = FeatureScore(cells_new=0, cells_below=0).choose(state, CUBE)  # the points search
    assert chosen is not None and chosen.container == 1
    skip, _ = state.unfit_skip(ext, 0.0, SEARCH_POINTS)
    assert skip[:2].tolist() == [1, 0]
    assert state.unfit_skip(ext, 1.0, SEARCH_POINTS)[0][0] == 0  # another weight: not known
    assert state.unfit_skip(ext, 0.0, SEARCH_CELLS)[0][0] == 0  # no point fits is not no cell fits
    twin = state.copy()
    assert twin.unfit_skip(ext, 0.0, SEARCH_POINTS)[0][0] == 1  # the copy shares what is known
    twin.place(Placement(0, 0, 0, 1, 1, 1, 1))  # container 0 changes in the copy only
    assert twin.unfit_skip(ext, 0.0, SEARCH_POINTS)[0][0] == 0
    assert state.unfit_skip(ext, 0.0, SEARCH_POINTS)[0][0] == 1


def test_a_cells_search_that_finds_a_container_full_counts_for_the_points() -> None:
    state = _one_full_one_empty()
    ext = state.fitting_extents(CUBE)[0]
    chosen = FeatureScore(cells_new=10**9, cells_below=10**9).choose(state, CUBE)  # every cell
    assert chosen is not None and chosen.container == 1
    assert state.unfit_skip(ext, 0.0, SEARCH_CELLS)[0][0] == 1
    assert state.unfit_skip(ext, 0.0, SEARCH_POINTS)[0][0] == 1


def test_the_kernels_mark_what_they_searched() -> None:
    state = _one_full_one_empty()
    ext = state.fitting_extents(CUBE)[0]
    out_s, out_i = np.empty(4), np.empty((4, 5), dtype=np.int64)
    skip, seen = np.zeros(4, dtype=np.uint8), np.zeros(4, dtype=np.uint8)
    w = np.zeros(kernels.N_FEATURES)
    args = (ext, 1, kernels.SCORE_FEATURES, w, True, 4, 4, out_s, out_i, state.limits(CUBE))
    n = kernels.rank_cells(state.heights, 0, 2, 2, *args, skip, seen)
    assert n > 0 and seen[:2].tolist() == [kernels.SEEN_EMPTY, kernels.SEEN_FIT]
    skip[1] = 1
    seen[:] = 0
    assert kernels.rank_cells(state.heights, 0, 2, 2, *args, skip, seen) == 0  # container 1 skipped
    assert seen[:2].tolist() == [kernels.SEEN_EMPTY, 0]
    seen[:] = 0
    assert kernels.rank_points(state.heights, 2, state.points, state.n_points, *args, skip, seen) == 0
    assert seen[:2].tolist() == [kernels.SEEN_EMPTY, 0]


def _replayed(state: ShipmentState) -> ShipmentState:
    """The same containers, rebuilt from the placements: nothing known of any search."""
    fresh = ShipmentState(state.container, state.max_containers, state.support)
    for p, b in zip(state.placements, state.boxes, strict=True):
        fresh.place(p, b if b is not None else Box(1, 1, 1))
    return fresh


def _flow(seed: int, n: int) -> list[Box]:
    rng = random.Random(seed)
    out = []
    for _ in range(n):
        weight = rng.choice((0.0, 0.0, rng.uniform(1, 8)))
        max_load = rng.choice((None, None, rng.uniform(0, 20))) if weight else None
        out.append(Box(rng.randint(2, 7), rng.randint(2, 6), rng.randint(2, 6), weight=weight, max_load=max_load))
    return out


@pytest.mark.parametrize("support", ["corners", "none"])
@pytest.mark.parametrize("seed", [1, 2])
def test_rankings_with_the_memo_equal_those_of_a_state_that_knows_nothing(seed: int, support: str) -> None:
    """Look-ahead roll-outs and picks fill the memo through many copies; at every decision each box's
    ranking on the live state equals its ranking on the same containers replayed afresh."""
    boxes = _flow(seed, 90)
    state = ShipmentState(ContainerSpec(14, 10, 10, max_weight=150.0), max_containers=8, support=support)
    policies = [FeatureScore(), FeatureScore().planning(), make_policy("walle")]
    for n, box in enumerate(boxes):
        ahead = boxes[n + 1 : n + 5]
        if n % 2:
            chosen = planning.lookahead(policies[0], state, box, ahead, k=3, depth=4)
        else:
            picked = planning.pick(policies[0], state, [box, *ahead[:3]], ahead[3:])
            chosen = None if picked is None or picked.index else picked.placement
        fresh = _replayed(state)
        for b in [box, *ahead]:
            for policy in policies:
                rank = getattr(policy, "rank")  # noqa: B009 (every policy here ranks)
                assert rank(state, b, 3) == rank(fresh, b, 3)
        if chosen is not None:
            state.place(chosen, box)
    assert state.n_open >= 2  # the flow spilled over containers, where the memo acts
