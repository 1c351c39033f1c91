"""WallE.rank on hand cases, in the seed's units (WallESeed, whose S is easy to compute by hand): best
first, ties by (container, x, y, orientation), no duplicates, top-K shorter when fewer candidates
exist, the seed's search space, and the in_order / lined_up orderings across containers. The
scale-free units are checked by hand in tests/engine/test_engine_features.py."""

from __future__ import annotations

import pytest

from service.engine import Box, ContainerSpec, Placement, ShipmentState
from service.policies import WallESeed


def _where(ranked: list[Placement]) -> list[tuple[int, int, int]]:
    return [(p.container, p.x, p.y) for p in ranked]


def _scores(ranked: list[Placement]) -> list[float]:
    scores = [p.score for p in ranked]
    assert all(s is not None for s in scores), "WallE gives every candidate its S"
    return [float(s) for s in scores if s is not None]


def test_cells_on_an_empty_container_ranked_by_hand() -> None:
    # 2 x 2 x 2 cube, empty 4 x 4 x 4 container: anchors x, y in 0..2, all at z = 0, top 2.
    # Ring cells are all 0, so G_var = 2 * (number of ring cells), G_high = G_flush = 0:
    #   corner anchors: 4 ring cells -> S = -0.75*8 - 0.01*(x+y) = -6 - 0.01*(x+y)
    #   edge anchors:   6 ring cells -> S = -9 - 0.01*(x+y);  centre (1, 1): 8 -> -12.02
    state = ShipmentState(ContainerSpec(4, 4, 4), 1)
    ranked = WallESeed(search="cells").rank(state, Box(2, 2, 2), 20)
    assert len(ranked) == 9  # top-20 asked, only 9 candidates exist
    assert _where(ranked) == [
        (0, 0, 0),  # -6.00
        (0, 0, 2),  # -6.02, tie with (2, 0): lower x first
        (0, 2, 0),  # -6.02
        (0, 2, 2),  # -6.04
        (0, 0, 1),  # -9.01, tie with (1, 0)
        (0, 1, 0),  # -9.01
        (0, 1, 2),  # -9.03, tie with (2, 1)
        (0, 2, 1),  # -9.03
        (0, 1, 1),  # -12.02
    ]
    expected = [-6.0, -6.02, -6.02, -6.04, -9.01, -9.01, -9.03, -9.03, -12.02]
    assert _scores(ranked) == pytest.approx(expected, abs=1e-12)
    assert all(p.z == 0 and p.orientation == "lwh" for p in ranked)
    # the top-3 is the head of the same list
    assert WallESeed(search="cells").rank(state, Box(2, 2, 2), 3) == ranked[:3]


def test_points_on_an_empty_container_use_the_seeds_offsets() -> None:
    # search space {(0, 0)}: anchors (0 + sx*2, 0 + sy*2), sx, sy in {-1, 0, 1}, inside -> the 4 corners
    state = ShipmentState(ContainerSpec(4, 4, 4), 1)
    ranked = WallESeed().rank(state, Box(2, 2, 2), 20)
    assert _where(ranked) == [(0, 0, 0), (0, 0, 2), (0, 2, 0), (0, 2, 2)]


def test_equal_scores_go_to_the_earlier_orientation() -> None:
    # 2 x 1 x 1 this side up in an empty 4 x 4 x 4: at (0, 0) both lwh (2 x 1) and wlh (1 x 2) have a
    # ring of 3 cells at 0 against top 1: S = -0.75*3 = -2.25 for both; lwh is orientation 0
    state = ShipmentState(ContainerSpec(4, 4, 4), 1)
    ranked = WallESeed(search="cells").rank(state, Box(2, 1, 1, frozenset({"height"})), 2)
    assert [(p.x, p.y, p.orientation) for p in ranked] == [(0, 0, "lwh"), (0, 0, "wlh")]
    assert ranked[0].score == ranked[1].score == pytest.approx(-2.25)


def test_no_duplicates_when_points_share_anchors() -> None:
    # after two boxes the points (0,0), (2,0), (0,2), (2,2), (4,0), (4,2)... reach the same anchors
    # from several sides; each (container, x, y, orientation) appears once
    state = ShipmentState(ContainerSpec(6, 6, 6), 1)
    state.place(Placement(0, 0, 0, 0, 2, 2, 2))
    state.place(Placement(0, 2, 0, 0, 2, 2, 2))
    ranked = WallESeed().rank(state, Box(2, 2, 2), 100)
    keys = [(p.container, p.x, p.y, p.orientation) for p in ranked]
    assert len(keys) == len(set(keys))
    assert (0, 0, 0, "lwh") in keys and (0, 4, 0, "lwh") in keys
    scores = _scores(ranked)
    assert scores == sorted(scores, reverse=True)  # single container: best S first


def _two_containers() -> ShipmentState:
    """Container 0 (4 x 4 x 4) floored at level 3; container 1 holds one unit cube at the origin."""
    state = ShipmentState(ContainerSpec(4, 4, 4), 2)
    state.place(Placement(0, 0, 0, 0, 4, 4, 3))
    state.place(Placement(1, 0, 0, 0, 1, 1, 1))
    return state


@pytest.mark.parametrize("search", ["points", "cells"])
def test_in_order_fills_the_earlier_container_first(search: str) -> None:
    # a unit cube: best in container 0 is (0, 0) at z = 3: ring 2 cells at 3 vs top 4 ->
    #   S = -0.75*2 - 0.01*0 - 1*3 = -4.5
    # container 1 at (1, 0), z = 0: ring (0,0) = 1 flush, (2,0), (1,1) at 0 -> G_var 2, G_flush 1:
    #   S = -1.5 + 1 - 0.01*(1*4 + 1 + 0) = -0.55, far better; (0, 1) mirrors it with the same
    #   S (ring (0,0) flush, (1,1), (0,2) at 0; i + j = 4 + 0 + 1) and wins the tie on lower x
    state = _two_containers()
    in_order = WallESeed(search=search).rank(state, Box(1, 1, 1), 50)  # type: ignore[arg-type]
    assert (in_order[0].container, in_order[0].x, in_order[0].y, in_order[0].z) == (0, 0, 0, 3)
    assert in_order[0].score == pytest.approx(-4.5)
    cs = [p.container for p in in_order]
    assert cs == sorted(cs), "in_order: every container-0 candidate before any container-1 one"
    lined_up = WallESeed(search=search, containers="lined_up").rank(state, Box(1, 1, 1), 50)  # type: ignore[arg-type]
    assert (lined_up[0].container, lined_up[0].x, lined_up[0].y, lined_up[0].z) == (1, 0, 1, 0)
    assert (lined_up[1].container, lined_up[1].x, lined_up[1].y, lined_up[1].z) == (1, 1, 0, 0)
    assert lined_up[1].score == lined_up[0].score
    assert lined_up[0].score == pytest.approx(-0.55)
    scores = _scores(lined_up)
    assert scores == sorted(scores, reverse=True), "lined_up: S alone decides across containers"
    assert sorted(_where(in_order)) == sorted(_where(lined_up)), "same candidates, different order"


def test_choose_is_the_head_of_rank() -> None:
    state = _two_containers()
    for policy in (WallESeed(), WallESeed(search="cells"), WallESeed(containers="lined_up")):
        assert policy.choose(state, Box(1, 2, 1)) == policy.rank(state, Box(1, 2, 1), 5)[0]


def test_custom_alphas_change_the_choice() -> None:
    # lined up, a pure -h score picks the floor (only container 1 has z = 0 left), a pure +h score
    # the highest resting level (container 0's floor at 3)
    state = _two_containers()
    low = WallESeed(alphas=(0, 0, 0, 0, 1), containers="lined_up").choose(state, Box(1, 1, 1))
    assert low is not None and low.z == 0 and low.container == 1
    high = WallESeed(alphas=(0, 0, 0, 0, -1), containers="lined_up").choose(state, Box(1, 1, 1))
    assert high is not None and high.z == 3 and high.container == 0


def test_bad_options_are_refused() -> None:
    with pytest.raises(ValueError, match="five weights"):
        WallESeed(alphas=(1, 2, 3))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="search must be"):
        WallESeed(search="everywhere")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="containers must be"):
        WallESeed(containers="random")  # type: ignore[arg-type]


def test_points_fall_back_to_every_cell_before_opening_a_container() -> None:
    # 3 x 3 x 3, support none, a 1 x 1 x 2 box at (1, 0): search points (0,0), (1,0), (2,0), (1,1), (2,1).
    # A 3 x 2 x 3 box must keep off (1, 0) (2 + 3 > 3): only lwh at (0, 1) does, and no point reaches
    # it ((0,0) + (0, 2) sticks out at y = 4; (1,1) and (2,1) leave no room along x). The documented
    # fallback tries every cell of the open containers before opening container 1.
    state = ShipmentState(ContainerSpec(3, 3, 3), 2, "none")
    state.place(Placement(0, 1, 0, 0, 1, 1, 2))
    box = Box(3, 2, 3)
    ranked = WallESeed().rank(state, box, 5)
    assert [(p.container, p.x, p.y, p.z, p.orientation) for p in ranked] == [(0, 0, 1, 0, "lwh")]
    assert WallESeed(search="cells").rank(state, box, 5) == ranked
