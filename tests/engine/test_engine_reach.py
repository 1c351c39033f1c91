"""What a gap can still hold: kernels.reach_floor against a brute-force enumeration, and the state's
record of the sides and box kinds placed so far (ShipmentState.reach, .repetition)."""

from __future__ import annotations

import itertools

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from service.engine import Box, ContainerSpec, Placement, ShipmentState, kernels


def _sums_up_to(sides: tuple[int, ...], n: int) -> set[int]:
    """Every total <= n of the sides, each used any number of times (enumerated, not a DP)."""
    totals = set()
    counts = [range(n // s + 1) for s in sides]
    for combo in itertools.product(*counts):
        total = sum(c * s for c, s in zip(combo, sides, strict=True))
        if total <= n:
            totals.add(total)
    return totals


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(1, 9), min_size=1, max_size=3, unique=True), st.integers(0, 40))
def test_reach_floor_is_the_longest_exact_row(sides: list[int], n: int) -> None:
    best = kernels.reach_floor(np.asarray(sides, dtype=np.int64), n)
    totals = _sums_up_to(tuple(sides), n)
    assert best.shape == (n + 1,)
    assert [int(b) for b in best] == [max(t for t in totals if t <= v) for v in range(n + 1)]


def test_reach_floor_hand_case() -> None:
    # rows of 3s and 5s: 3, 5, 6, 8, 9, 10, 11, ... (every length from 8 on)
    best = kernels.reach_floor(np.asarray([5, 3], dtype=np.int64), 12)
    assert list(best) == [0, 0, 0, 3, 3, 5, 6, 6, 8, 9, 10, 11, 12]


def test_state_reach_counts_placed_sides_and_the_box_in_hand() -> None:
    state = ShipmentState(ContainerSpec(20, 10, 12), 2)
    empty = state.reach(Box(7, 7, 7))
    assert len(empty) == 21  # up to the container's longest side
    assert empty[13] == 7 and empty[14] == 14  # nothing placed: rows of the box in hand only
    state.place(Placement(0, 0, 0, 0, 4, 3, 5), Box(4, 3, 5))
    best = state.reach(Box(7, 7, 7))
    assert best[2] == 0 and best[13] == 13 and best[11] == 11  # 3 + 4 + 4, 4 + 7
    assert state.reach(Box(4, 3, 5))[2] == 0  # the box's own sides are already counted
    copy = state.copy()
    copy.place(Placement(0, 4, 0, 0, 2, 2, 2), Box(2, 2, 2))
    assert copy.reach(Box(4, 3, 5))[2] == 2 and state.reach(Box(4, 3, 5))[2] == 0  # the copy is independent


def test_repetition_is_one_minus_distinct_kinds_per_box() -> None:
    state = ShipmentState(ContainerSpec(20, 20, 20), 1)
    assert state.repetition == 0.0
    state.place(Placement(0, 0, 0, 0, 4, 3, 5), Box(4, 3, 5))
    assert state.repetition == 0.0
    state.place(Placement(0, 4, 0, 0, 5, 4, 3), Box(3, 4, 5))  # the same kind, turned
    assert state.repetition == 0.5
    state.place(Placement(0, 9, 0, 0, 2, 2, 2), Box(2, 2, 2))
    assert state.repetition == 1 - 2 / 3
    assert state.copy().repetition == state.repetition
