"""ShipmentState and the feasibility kernels against the brute-force oracle, and the WallE search
space update (kernels.update_points) on hand cases."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from service.engine import Box, ContainerSpec, InvalidInput, Placement, ShipmentState, kernels
from tests.checker import replay
from tests.engine import brute_force as bf
from tests.engine.helpers import as_row, assert_unchanged, replayed, search_points, snapshot

SUPPORT_CODE = {"none": kernels.NONE, "corners": kernels.CORNERS, "full": kernels.FULL}


# -- the search space ----------------------------------------------------------------------------


def _points(rows: list[tuple[int, int, int]], room: int = 8) -> np.ndarray:
    out = np.zeros((len(rows) + room, 3), dtype=np.int32)
    out[: len(rows)] = rows
    return out


def test_update_points_removes_points_under_the_box_and_adds_its_corners() -> None:
    points = _points([(0, 0, 0), (0, 0, 1), (0, 1, 2), (0, 2, 2), (0, 4, 4), (1, 1, 1), (0, 0, 3)])
    # box in container 0 at (0, 0), 2 x 3: footprint [0, 2) x [0, 3)
    n = kernels.update_points(points, 7, 0, 0, 0, 2, 3, 5, 5)
    assert [tuple(p) for p in points[:n]] == [
        (0, 0, 0),  # the box's own corner stays: the anchor for stacking on its top
        # (0, 0, 1) and (0, 1, 2) were strictly under the footprint: removed
        (0, 2, 2),  # x = 2 is on the footprint's edge, not under it: kept
        (0, 4, 4),
        (1, 1, 1),  # another container: untouched
        (0, 0, 3),  # y = 3 is the edge: kept; it is also the corner (x, y + dy), so not added twice
        (0, 2, 0),  # new corners (x + dx, y), (x + dx, y + dy); (x, y + dy) was present
        (0, 2, 3),
    ]


def test_update_points_keeps_far_wall_corners() -> None:
    points = _points([(0, 0, 0), (0, 3, 3)])
    # a 2 x 2 box in the far corner of a 5 x 5 container: its far corners lie on the walls x = 5 / y = 5
    n = kernels.update_points(points, 2, 0, 3, 3, 2, 2, 5, 5)
    assert [tuple(p) for p in points[:n]] == [(0, 0, 0), (0, 3, 3), (0, 5, 3), (0, 3, 5), (0, 5, 5)]


def test_state_search_points_follow_placements() -> None:
    state = ShipmentState(ContainerSpec(6, 4, 5), 3)
    assert search_points(state).shape == (0, 3)
    assert [tuple(p) for p in search_points(state, with_next=True)] == [(0, 0, 0)]
    state.place(Placement(0, 0, 0, 0, 3, 2, 1))
    assert {tuple(p) for p in search_points(state)} == {(0, 0, 0), (0, 3, 0), (0, 0, 2), (0, 3, 2)}
    state.place(Placement(0, 3, 0, 0, 3, 4, 1))  # covers (3, 2): removed, except its own corner (3, 0)
    assert {tuple(p) for p in search_points(state)} == {(0, 0, 0), (0, 3, 0), (0, 0, 2), (0, 6, 0), (0, 3, 4),
                                                         (0, 6, 4)}
    state.place(Placement(1, 0, 0, 0, 1, 1, 1))  # opening container 1 adds its origin
    assert {tuple(p) for p in search_points(state) if p[0] == 1} == {(1, 0, 0), (1, 1, 0), (1, 0, 1), (1, 1, 1)}
    assert tuple(search_points(state, with_next=True)[-1]) == (2, 0, 0)


# -- feasibility against the oracle --------------------------------------------------------------


@st.composite
def shipments(draw: st.DrawFn) -> tuple[tuple[int, int, int], str, list[tuple[int, int, int, int, int]]]:
    container = (draw(st.integers(2, 9)), draw(st.integers(2, 9)), draw(st.integers(2, 12)))
    support = draw(st.sampled_from(["none", "corners", "full"]))
    tries = draw(
        st.lists(
            st.tuples(
                st.integers(-1, container[0]), st.integers(-1, container[1]),
                st.integers(1, 4), st.integers(1, 4), st.integers(1, 4),
            ),
            min_size=1, max_size=40,
        )
    )
    return container, support, tries


@settings(max_examples=100, deadline=None)
@given(shipments())
def test_check_and_place_agree_with_the_oracle(
    case: tuple[tuple[int, int, int], str, list[tuple[int, int, int, int, int]]],
) -> None:
    container, support, tries = case
    state = ShipmentState(ContainerSpec(*container), 1, support)
    oracle = bf.Oracle(container, 1, support)
    rows = []
    for x, y, dx, dy, dz in tries:
        extent = (dx, dy, dz)
        z = oracle.rest(0, x, y, extent)
        hm = state.heights[0]
        # the kernels on their own: one anchor, and every anchor at once
        code = SUPPORT_CODE[support]
        assert kernels.rest_level(hm, x, y, dx, dy, dz, container[2], code) == z
        expected_levels = oracle.levels(0, extent)
        if expected_levels.size:
            assert np.array_equal(kernels.level_map(hm, dx, dy, dz, container[2], code), expected_levels)
        # and whether any anchor at all takes it, the scan stopping at the first
        assert kernels.rests_anywhere(hm, dx, dy, dz, container[2], code) == bool((expected_levels >= 0).any())
        for wrong_z in {max(z, 0) - 1, max(z, 0) + 1}:
            p = Placement(0, x, y, wrong_z, dx, dy, dz)
            before = snapshot(state)
            assert state.check(p) is not None
            with pytest.raises(InvalidInput, match="infeasible placement"):
                state.place(p)
            assert_unchanged(state, before)
        p = Placement(0, x, y, max(z, 0), dx, dy, dz)
        if z < 0:
            before = snapshot(state)
            assert state.check(p) is not None
            with pytest.raises(InvalidInput, match="infeasible placement"):
                state.place(p)
            assert_unchanged(state, before)
            continue
        assert state.check(p) is None
        state.place(p)
        oracle.apply(*as_row(p))
        rows.append(as_row(p))
        assert np.array_equal(state.heights[0], oracle.cols[0])
    if rows:
        replay(container, rows, support=support, max_containers=1)
        assert state.packed_volume[0] == sum(r[4] * r[5] * r[6] for r in rows)
        assert state.fill == pytest.approx(state.packed_volume[0] / np.prod(container))


# -- the state's bookkeeping ---------------------------------------------------------------------


def test_replay_rebuilds_and_checks() -> None:
    log = [Placement(0, 0, 0, 0, 2, 2, 2), Placement(1, 0, 0, 0, 1, 1, 1), Placement(0, 0, 0, 2, 1, 1, 1)]
    state = replayed(ContainerSpec(3, 3, 3), 2, "corners", log)
    assert state.placements == log
    assert state.n_open == 2
    assert state.heights[0][0, 0] == 3
    with pytest.raises(InvalidInput, match="must rest at z=0"):
        replayed(ContainerSpec(3, 3, 3), 2, "corners", [*log, Placement(0, 2, 2, 1, 1, 1, 1)])


def test_open_heights_are_the_open_containers() -> None:
    state = ShipmentState(ContainerSpec(3, 3, 3), 2)
    assert state.open_heights().shape == (0, 3, 3)
    state.place(Placement(0, 0, 0, 0, 1, 1, 1))
    assert state.open_heights().shape == (1, 3, 3) and state.open_heights()[0, 0, 0] == 1


def test_many_containers_grow_the_arrays() -> None:
    state = ShipmentState(ContainerSpec(2, 2, 1), 9)
    for c in range(9):
        state.place(Placement(c, 0, 0, 0, 2, 2, 1))
    assert state.n_open == 9 and not state.can_open
    assert state.fill == 1.0
    assert len(search_points(state)) == 9 * 4
    assert state.check(Placement(9, 0, 0, 0, 1, 1, 1)) == "container 9 is outside 0..8"


def test_fitting_extents_drop_orientations_too_big_for_the_container() -> None:
    state = ShipmentState(ContainerSpec(5, 3, 2), 1)
    ext, idx = state.fitting_extents(Box(1, 4, 2))
    # orientations: lwh (1,4,2), wlh (4,1,2), lhw (1,2,4), hlw (2,1,4), whl (4,2,1), hwl (2,4,1)
    assert [tuple(e) for e in ext] == [(4, 1, 2), (4, 2, 1)]
    assert list(idx) == [1, 4]


def test_copy_is_independent_and_decides_like_the_original() -> None:
    from service.policies import FeatureScore

    spec = ContainerSpec(10, 8, 6)
    state = ShipmentState(spec, 3, "corners")
    policy = FeatureScore()
    boxes = [Box(4, 3, 2), Box(5, 5, 3), Box(2, 2, 2), Box(6, 4, 4), Box(3, 3, 5)]
    for b in boxes[:3]:
        p = policy.choose(state, b)
        assert p is not None
        state.place(p)
    before = snapshot(state)
    twin = state.copy()
    assert_unchanged(twin, before)  # the copy starts equal
    # placing into the copy (opening containers too) leaves the original as it was
    for b in boxes[3:] * 4:
        p = policy.choose(twin, b)
        if p is not None:
            twin.place(p)
    assert twin.boxes_placed > state.boxes_placed and twin.n_open > state.n_open
    assert_unchanged(state, before)
    # and the original still decides exactly as a state replayed from its log would
    fresh = replayed(spec, 3, "corners", state.placements)
    for b in boxes:
        assert policy.choose(state, b) == policy.choose(fresh, b)
    # the copy's placements replay under the independent checker
    replay((10, 8, 6), [as_row(p) for p in twin.placements], support="corners", max_containers=3)
