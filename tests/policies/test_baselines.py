"""The seed's three baselines on tiny cases worked out by hand.

first_fit: orientation outermost, then the open containers, then the top view row by row (y outer,
x inner); the orientation changes only when no open container has a feasible anchor for it.
floor_building: the lowest resting level z over all open containers and orientations;
column_building: the highest. Ties: earlier container, then row-major order, then orientation.
All three open a new container only when no open one has any feasible anchor, and return None
when nothing fits and max_containers is reached.
"""

from __future__ import annotations

import pytest

from service.engine import Box, ContainerSpec, Placement, ShipmentState
from service.policies import ColumnBuilding, FirstFit, FloorBuilding, Policy
from tests.engine.helpers import assert_unchanged, snapshot

BASELINES: list[type[Policy]] = [FirstFit, FloorBuilding, ColumnBuilding]


def _at(p: Placement | None) -> tuple[int, int, int, int, str]:
    assert p is not None
    return (p.container, p.x, p.y, p.z, p.orientation)


def _state(container: tuple[int, int, int], max_containers: int, *placed: Placement) -> ShipmentState:
    state = ShipmentState(ContainerSpec(*container), max_containers, "corners")
    for p in placed:
        state.place(p)
    return state


def test_first_fit_scans_row_by_row() -> None:
    # 4 x 3 x 3 container; a 2 x 1 x 1 box covers (0, 0) and (1, 0). A 1 x 1 x 3 box (this side up)
    # cannot stand on it (1 + 3 > 3). Row y = 0 is scanned first, x inner: (2, 0) before (0, 1).
    state = _state((4, 3, 3), 1, Placement(0, 0, 0, 0, 2, 1, 1))
    assert _at(FirstFit().choose(state, Box(1, 1, 3, frozenset({"height"})))) == (0, 2, 0, 0, "lwh")


def test_first_fit_takes_the_first_anchor_even_if_high() -> None:
    # top view along x: levels 2, 1, 0 (W = 1, H = 3). A unit cube fits everywhere; first fit takes x = 0.
    state = _state((3, 1, 3), 1, Placement(0, 0, 0, 0, 1, 1, 2), Placement(0, 1, 0, 0, 1, 1, 1))
    assert _at(FirstFit().choose(state, Box(1, 1, 1))) == (0, 0, 0, 2, "lwh")
    assert _at(FloorBuilding().choose(state, Box(1, 1, 1))) == (0, 2, 0, 0, "lwh")
    assert _at(ColumnBuilding().choose(state, Box(1, 1, 1))) == (0, 0, 0, 2, "lwh")


def _blocked() -> Placement:
    """A 1 x 3 x 1 wall across the middle of a 3 x 3 x 1 container: no 3 x 1 row is free,
    the columns x = 0 and x = 2 are."""
    return Placement(0, 1, 0, 0, 1, 3, 1)


def test_first_fit_turns_the_box_before_opening_a_container() -> None:
    state = _state((3, 3, 1), 2, _blocked())
    box = Box(3, 1, 1, frozenset({"height"}))  # lwh = 3 x 1, wlh = 1 x 3
    assert _at(FirstFit().choose(state, box)) == (0, 0, 0, 0, "wlh")


def test_first_fit_keeps_the_orientation_while_any_open_container_fits_it() -> None:
    # container 0 only takes the turned box; container 1 (open) takes it as it comes: lwh wins
    state = _state((3, 3, 1), 3, _blocked(), Placement(1, 0, 2, 0, 1, 1, 1))
    box = Box(3, 1, 1, frozenset({"height"}))
    assert _at(FirstFit().choose(state, box)) == (1, 0, 0, 0, "lwh")


@pytest.mark.parametrize("policy", BASELINES)
def test_new_container_only_when_no_open_one_fits(policy: type[Policy]) -> None:
    # container 0 floored at 2 of 3: a unit cube still fits there (z = 2), so no new container,
    # even for floor building (a new container would offer z = 0)
    state = _state((2, 2, 3), 2, Placement(0, 0, 0, 0, 2, 2, 2))
    assert _at(policy().choose(state, Box(1, 1, 1)))[:4] == (0, 0, 0, 2)
    # a 1 x 1 x 2 box this side up no longer fits container 0: container 1 opens, at its origin
    assert _at(policy().choose(state, Box(1, 1, 2, frozenset({"height"})))) == (1, 0, 0, 0, "lwh")
    # lying down is allowed: 2 x 1 x 1 fits on top of container 0 (first fit: lwh is 1 x 1 x 2,
    # too tall; the next orientation in order that fits)
    turned = policy().choose(state, Box(1, 1, 2))
    assert turned is not None and turned.container == 0 and turned.z == 2 and turned.dz == 1


def test_floor_and_column_compare_levels_across_open_containers() -> None:
    # 2 x 2 x 3 containers: container 0 floored at 1, container 1 holds a 1 x 1 x 2 tower at (0, 0)
    state = _state((2, 2, 3), 3, Placement(0, 0, 0, 0, 2, 2, 1), Placement(1, 0, 0, 0, 1, 1, 2))
    cube = Box(1, 1, 1)
    assert _at(FloorBuilding().choose(state, cube)) == (1, 1, 0, 0, "lwh")  # z = 0 only in container 1
    assert _at(ColumnBuilding().choose(state, cube)) == (1, 0, 0, 2, "lwh")  # on the tower
    assert _at(FirstFit().choose(state, cube)) == (0, 0, 0, 1, "lwh")  # first container, first anchor


def test_ties_go_row_major() -> None:
    # 3 x 3 x 3: towers of 2 at (2, 0) and (0, 1). Column building: both at z = 2; row y = 0 comes
    # first, so (2, 0) wins over (0, 1) although its x is larger.
    state = _state((3, 3, 3), 1, Placement(0, 2, 0, 0, 1, 1, 2), Placement(0, 0, 1, 0, 1, 1, 2))
    assert _at(ColumnBuilding().choose(state, Box(1, 1, 1))) == (0, 2, 0, 2, "lwh")
    # floor building: z = 0 at (0, 0) first, then (1, 0) once (0, 0) is taken
    assert _at(FloorBuilding().choose(state, Box(1, 1, 1))) == (0, 0, 0, 0, "lwh")
    state.place(Placement(0, 0, 0, 0, 1, 1, 1))
    assert _at(FloorBuilding().choose(state, Box(1, 1, 1))) == (0, 1, 0, 0, "lwh")


def test_equal_levels_go_to_the_earlier_orientation() -> None:
    # empty 3 x 3 x 3, a 2 x 1 x 1 box: every orientation rests at z = 0 at (0, 0); lwh is first
    state = _state((3, 3, 3), 1)
    for policy in BASELINES:
        assert _at(policy().choose(state, Box(2, 1, 1))) == (0, 0, 0, 0, "lwh")


@pytest.mark.parametrize("policy", BASELINES)
def test_none_when_the_last_container_is_full(policy: type[Policy]) -> None:
    state = _state((2, 2, 2), 2, Placement(0, 0, 0, 0, 2, 2, 2), Placement(1, 0, 0, 0, 2, 2, 1))
    before = snapshot(state)
    assert policy().choose(state, Box(2, 2, 2)) is None  # fits no open container, none may open
    assert_unchanged(state, before)
    assert _at(policy().choose(state, Box(2, 2, 1)))[:4] == (1, 0, 0, 1)


@pytest.mark.parametrize("policy", BASELINES)
def test_first_box_opens_container_zero(policy: type[Policy]) -> None:
    state = _state((5, 4, 3), 2)
    box = Box(4, 5, 3)  # lwh 4 x 5 is too wide (W = 4); wlh 5 x 4 fits
    assert _at(policy().choose(state, box)) == (0, 0, 0, 0, "wlh")
