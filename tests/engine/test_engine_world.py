"""World types: orientation counts and order, and bad input refused with a clear message while the
shipment state stays exactly as it was."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from service.engine import DIMENSIONS, Box, ContainerSpec, InvalidInput, Placement, ShipmentState, Support
from service.policies import HEURISTICS, WallE
from tests.checker import GivenBox, allowed_extents
from tests.engine import brute_force as bf
from tests.engine.helpers import assert_unchanged, snapshot

ALL_POLICIES: list[Callable[[], Any]] = [*HEURISTICS.values(), lambda: WallE(search="cells")]


# -- orientations ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("sides", "vertical", "count"),
    [
        ((2, 2, 2), DIMENSIONS, 1),  # cube
        ((2, 2, 3), DIMENSIONS, 3),  # two equal sides: 3 distinct extents
        ((3, 2, 3), DIMENSIONS, 3),
        ((2, 3, 4), DIMENSIONS, 6),  # all distinct
        ((2, 3, 4), ("height",), 2),  # this side up: the footprint turned by 90 degrees
        ((3, 3, 4), ("height",), 1),  # this side up on a square footprint
        ((2, 3, 4), ("height", "width"), 4),
        ((2, 2, 2), ("length",), 1),
    ],
)
def test_orientation_counts(sides: tuple[int, int, int], vertical: tuple[str, ...], count: int) -> None:
    box = Box(*sides, frozenset(vertical))
    assert len(box.orientations) == count
    assert box.extents.shape == (count, 3)


def test_orientation_order_and_names() -> None:
    box = Box(2, 3, 4)
    # up = height first (length, width swapped second), then width up, then length up
    assert [(o.name, o.dx, o.dy, o.dz) for o in box.orientations] == [
        ("lwh", 2, 3, 4),
        ("wlh", 3, 2, 4),
        ("lhw", 2, 4, 3),
        ("hlw", 4, 2, 3),
        ("whl", 3, 4, 2),
        ("hwl", 4, 3, 2),
    ]


def test_this_side_up_keeps_height_vertical() -> None:
    box = Box(5, 7, 9, frozenset({"height"}))
    assert {(o.dx, o.dy, o.dz) for o in box.orientations} == {(5, 7, 9), (7, 5, 9)}


@settings(max_examples=100, deadline=None)
@given(
    sides=st.tuples(st.integers(1, 4), st.integers(1, 4), st.integers(1, 4)),
    vertical=st.frozensets(st.sampled_from(DIMENSIONS), min_size=1),
)
def test_orientations_match_the_checker(sides: tuple[int, int, int], vertical: frozenset[str]) -> None:
    box = Box(*sides, vertical)
    extents = [(o.dx, o.dy, o.dz) for o in box.orientations]
    assert len(set(extents)) == len(extents), "duplicate orientations"
    assert set(extents) == allowed_extents(GivenBox(*sides, vertical))
    assert extents == bf.orientations(*sides, vertical)  # the documented order
    # the name says which box side lies along each axis
    value = {"l": sides[0], "w": sides[1], "h": sides[2]}
    for o in box.orientations:
        assert sorted(o.name) == ["h", "l", "w"]
        assert (value[o.name[0]], value[o.name[1]], value[o.name[2]]) == (o.dx, o.dy, o.dz)


# -- bad input: boxes -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"length": 0, "width": 1, "height": 1}, r"box length must be >= 1, got 0"),
        ({"length": 1, "width": -3, "height": 1}, r"box width must be >= 1, got -3"),
        ({"length": 1, "width": 1, "height": 2.5}, r"box height must be an integer number of grid cells, got 2.5"),
        ({"length": 2.0, "width": 1, "height": 1}, r"box length must be an integer"),
        ({"length": True, "width": 1, "height": 1}, r"box length must be an integer number of grid cells, got True"),
        ({"length": "3", "width": 1, "height": 1}, r"box length must be an integer"),
        ({"length": None, "width": 1, "height": 1}, r"box length must be an integer"),
        ({"length": 1, "width": 1, "height": 1, "vertical": frozenset()}, r"vertical must name at least one"),
        ({"length": 1, "width": 1, "height": 1, "vertical": []}, r"vertical must name at least one"),
        ({"length": 1, "width": 1, "height": 1, "vertical": {"up"}}, r"vertical has unknown dimensions \['up'\]"),
        ({"length": 1, "width": 1, "height": 1, "vertical": {"height", "depth"}}, r"unknown dimensions \['depth'\]"),
        ({"length": 1, "width": 1, "height": 1, "vertical": "height"}, r"vertical must be a list of dimension names"),
    ],
)
def test_bad_box_is_refused_and_state_unchanged(kwargs: dict[str, Any], message: str) -> None:
    state = ShipmentState(ContainerSpec(4, 4, 4), 2, "corners")
    state.place(Placement(0, 0, 0, 0, 2, 2, 2))
    before = snapshot(state)
    with pytest.raises(InvalidInput, match=message):
        Box(**kwargs)
    assert_unchanged(state, before)


def test_numpy_integers_are_accepted_as_sides() -> None:
    box = Box(np.int64(2), np.int32(3), np.int16(4))  # type: ignore[arg-type]
    assert (box.length, box.width, box.height) == (2, 3, 4)
    assert all(type(v) is int for v in (box.length, box.width, box.height))


@pytest.mark.parametrize(
    ("sides", "message"),
    [((0, 1, 1), r"container length must be >= 1"), ((1, 1, -2), r"container height must be >= 1"),
     ((1, 1.5, 1), r"container width must be an integer"), ((False, 1, 1), r"container length must be an integer")],
)
def test_bad_container_is_refused(sides: tuple[Any, Any, Any], message: str) -> None:
    with pytest.raises(InvalidInput, match=message):
        ContainerSpec(*sides)


@pytest.mark.parametrize("max_containers", [0, -1, True, 1.0, "2"])
def test_bad_max_containers_is_refused(max_containers: Any) -> None:
    with pytest.raises(InvalidInput, match="max_containers must be an integer >= 1"):
        ShipmentState(ContainerSpec(2, 2, 2), max_containers)


def test_bad_support_is_refused() -> None:
    with pytest.raises(InvalidInput, match="support must be one of none, corners, full; got 'bogus'"):
        ShipmentState(ContainerSpec(2, 2, 2), 1, "bogus")
    assert ShipmentState(ContainerSpec(2, 2, 2), 1, "FULL").support is Support.FULL


@pytest.mark.parametrize("make_policy", ALL_POLICIES)
@pytest.mark.parametrize(
    ("box", "fits"),
    [
        (Box(5, 1, 1), True),  # length up: 1 x 1 x 5 fits the 4 x 4 x 6 container
        (Box(5, 1, 1, frozenset({"height"})), False),  # 5 x 1 or 1 x 5 footprint: wider than 4
        (Box(1, 1, 5, frozenset({"length"})), False),  # length up: footprint 1 x 5 or 5 x 1
        (Box(1, 1, 5, frozenset({"height", "length"})), True),
        (Box(7, 7, 7), False),
        (Box(1, 1, 7), False),  # 7 tall is taller than H = 6; lying down, 7 long is wider than 4
    ],
)
def test_box_larger_than_container_in_every_allowed_orientation(
    make_policy: Callable[[], Any], box: Box, fits: bool
) -> None:
    state = ShipmentState(ContainerSpec(4, 4, 6), 2, "corners")
    state.place(Placement(0, 0, 0, 0, 1, 1, 1))
    before = snapshot(state)
    policy = make_policy()
    if fits:
        assert policy.choose(state, box) is not None
    else:
        with pytest.raises(InvalidInput, match=r"does not fit container 4x4x6 in any allowed orientation"):
            policy.choose(state, box)
    assert_unchanged(state, before)


def test_walle_rank_refuses_a_box_that_fits_nowhere_and_bad_k() -> None:
    state = ShipmentState(ContainerSpec(4, 4, 4), 1)
    with pytest.raises(InvalidInput, match="does not fit"):
        WallE().rank(state, Box(9, 1, 1, frozenset({"height"})), 3)
    with pytest.raises(ValueError, match="k must be >= 1"):
        WallE().rank(state, Box(1, 1, 1), 0)
    assert state.n_open == 0 and not state.placements


# -- bad input: placements ------------------------------------------------------------------------


def _state_with_two_boxes(support: str) -> ShipmentState:
    """Container 0 of 4 x 3 x 5: a 2 x 2 x 2 box at the origin and a 1 x 1 x 1 at (3, 0)."""
    state = ShipmentState(ContainerSpec(4, 3, 5), 2, support)
    state.place(Placement(0, 0, 0, 0, 2, 2, 2))
    state.place(Placement(0, 3, 0, 0, 1, 1, 1))
    return state


@pytest.mark.parametrize(
    ("support", "placement", "reason"),
    [
        ("corners", Placement(0, 0, 0, 1, 1, 1, 1), "must rest at z=2"),  # inside a placed box
        ("corners", Placement(0, 0, 0, 3, 1, 1, 1), "must rest at z=2"),  # floating
        ("none", Placement(0, 1, 0, 0, 2, 2, 1), "must rest at z=2"),  # below a placed box
        ("corners", Placement(0, 1, 0, 2, 2, 2, 1), "not supported under the 'corners' rule"),
        ("full", Placement(0, 0, 0, 2, 2, 3, 1), "not supported under the 'full' rule"),
        ("corners", Placement(0, 0, 0, 2, 2, 2, 4), "stick out of the container's top"),
        ("corners", Placement(0, 3, 0, 0, 2, 1, 1), "not inside the container"),
        ("corners", Placement(0, -1, 0, 0, 1, 1, 1), "not inside the container"),
        ("corners", Placement(0, 0, 2, 0, 1, 2, 1), "not inside the container"),
        ("corners", Placement(0, 2, 2, 0, 0, 1, 1), "extent must be >= 1"),
        ("corners", Placement(2, 0, 0, 0, 1, 1, 1), "outside 0..1"),
        ("corners", Placement(-1, 0, 0, 0, 1, 1, 1), "outside 0..1"),
    ],
)
def test_infeasible_placement_raises_and_changes_nothing(support: str, placement: Placement, reason: str) -> None:
    state = _state_with_two_boxes(support)
    before = snapshot(state)
    assert state.check(placement) is not None
    with pytest.raises(InvalidInput, match=reason):
        state.place(placement)
    assert_unchanged(state, before)


def test_container_cannot_be_skipped() -> None:
    state = ShipmentState(ContainerSpec(2, 2, 2), 3)
    before = snapshot(state)
    with pytest.raises(InvalidInput, match="container 1 cannot be opened before container 0"):
        state.place(Placement(1, 0, 0, 0, 1, 1, 1))
    assert_unchanged(state, before)


def test_full_shipment_refuses_a_new_container() -> None:
    state = ShipmentState(ContainerSpec(2, 2, 2), 1)
    state.place(Placement(0, 0, 0, 0, 2, 2, 2))
    before = snapshot(state)
    with pytest.raises(InvalidInput, match=r"container 1 is outside 0\.\.0"):
        state.place(Placement(1, 0, 0, 0, 1, 1, 1))
    for policy in ALL_POLICIES:
        assert policy().choose(state, Box(1, 1, 1)) is None
    assert_unchanged(state, before)


# -- non-integer and non-iterable input (once engine bugs: floats reached the kernels) ------------


@pytest.mark.parametrize(
    "placement",
    [
        Placement(0, 1.0, 0, 0, 1, 1, 1),  # type: ignore[arg-type]
        Placement(0, True, 0, 0, 1, 1, 1),
        Placement(0, 0, 0, 0, 1.5, 1, 1),  # type: ignore[arg-type]
        Placement(0, 0, 0, 0, 1, 1, 1.5),  # type: ignore[arg-type]
        Placement(0, 0, 0, 0.0, 1, 1, 1),  # type: ignore[arg-type]
        Placement(0.0, 0, 0, 0, 1, 1, 1),  # type: ignore[arg-type]
    ],
)
def test_non_integer_placement_is_refused_and_changes_nothing(placement: Placement) -> None:
    state = ShipmentState(ContainerSpec(4, 4, 4), 2)
    before = snapshot(state)
    try:
        with pytest.raises(InvalidInput, match="integer"):
            state.place(placement)
    finally:
        assert_unchanged(state, before)


@pytest.mark.parametrize("vertical", [None, 5])
def test_non_iterable_vertical_is_refused(vertical: Any) -> None:
    with pytest.raises(InvalidInput, match="vertical"):
        Box(1, 1, 1, vertical)


def test_support_none_object_is_not_the_none_rule() -> None:
    with pytest.raises(InvalidInput, match="support must be one of"):
        Support.parse(None)  # type: ignore[arg-type]
