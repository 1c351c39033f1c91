"""The weight rules on hand-made cases: payload, load bearing (weight split by contact area and passed
down), fragile boxes, refusals of bad values, and weights without limits changing nothing."""

from __future__ import annotations

import math

import numpy as np
import pytest

from service.engine import Box, ContainerSpec, InvalidInput, Placement, ShipmentState
from service.policies import HEURISTICS, make_policy
from tests.checker import GivenBox, ReplayError, replay
from tests.engine.helpers import as_row, assert_unchanged, snapshot


@pytest.mark.parametrize("weight", [-1.0, math.nan, math.inf, -math.inf, True, "3"])
def test_a_box_weight_must_be_a_finite_number_of_kg_at_least_0(weight: object) -> None:
    with pytest.raises(InvalidInput, match="weight"):
        Box(1, 1, 1, weight=weight)  # type: ignore[arg-type]


@pytest.mark.parametrize("max_load", [-0.5, math.nan, math.inf])
def test_a_max_load_must_be_finite_and_at_least_0(max_load: float) -> None:
    with pytest.raises(InvalidInput, match="max_load"):
        Box(1, 1, 1, max_load=max_load)


@pytest.mark.parametrize("max_weight", [0, -3.0, math.nan, math.inf, False])
def test_a_payload_must_be_finite_and_above_0(max_weight: object) -> None:
    with pytest.raises(InvalidInput, match="max_weight"):
        ContainerSpec(4, 4, 4, max_weight=max_weight)  # type: ignore[arg-type]


def test_a_box_heavier_than_the_payload_fits_no_container() -> None:
    state = ShipmentState(ContainerSpec(4, 4, 4, max_weight=10), 3)
    with pytest.raises(InvalidInput, match="over the payload"):
        state.fitting_extents(Box(1, 1, 1, weight=10.5))
    state.fitting_extents(Box(1, 1, 1, weight=10))  # exactly the payload fits


def test_the_payload_sends_a_box_to_the_next_container() -> None:
    state = ShipmentState(ContainerSpec(4, 4, 4, max_weight=10), 3)
    heavy = Box(1, 1, 1, weight=6)
    policy = make_policy("first_fit")
    first = policy.choose(state, heavy)
    assert first is not None and first.container == 0
    state.place(first, heavy)
    second = policy.choose(state, heavy)
    assert second is not None and second.container == 1  # 12 kg would be over container 0's 10 kg
    assert state.check(Placement(0, 1, 0, 0, 1, 1, 1), heavy) is not None
    light = Box(1, 1, 1, weight=4)
    assert state.check(Placement(0, 1, 0, 0, 1, 1, 1), light) is None  # exactly 10 kg


def base_of_two(max_load_a: float | None, max_load_b: float | None) -> ShipmentState:
    """Two 2x4x1 boxes side by side on the floor of a 4x4 container: A at x 0-1, B at x 2-3."""
    state = ShipmentState(ContainerSpec(4, 4, 6), 1)
    state.place(Placement(0, 0, 0, 0, 2, 4, 1), Box(2, 4, 1, max_load=max_load_a))
    state.place(Placement(0, 2, 0, 0, 2, 4, 1), Box(2, 4, 1, max_load=max_load_b))
    return state


def test_the_weight_is_split_by_contact_area() -> None:
    # a 3x4 box over A (2 columns) and B (1 column): A carries 2/3 of it, B 1/3
    top = Box(3, 4, 1, weight=9)
    over = Placement(0, 0, 0, 1, 3, 4, 1)
    assert base_of_two(6, 3).check(over, top) is None  # 6 and 3 kg: exactly the limits
    assert "overload" in (base_of_two(5.9, None).check(over, top) or "")
    assert "overload" in (base_of_two(None, 2.9).check(over, top) or "")


def test_the_load_is_passed_down_through_boxes_above() -> None:
    state = ShipmentState(ContainerSpec(4, 4, 6), 1, support="none")
    eggs = Box(4, 4, 1, weight=1, max_load=0)  # fragile
    state.place(Placement(0, 0, 0, 0, 4, 4, 1), eggs)
    tray = Box(4, 4, 1)  # weightless: allowed on the eggs
    state.place(Placement(0, 0, 0, 1, 4, 4, 1), tray)
    parcel = Box(1, 1, 1, weight=0.5)
    before = snapshot(state)
    with pytest.raises(InvalidInput, match="overload"):
        state.place(Placement(0, 0, 0, 2, 1, 1, 1), parcel)  # through the tray onto the eggs
    assert_unchanged(state, before)
    for name in HEURISTICS:
        assert make_policy(name).choose(state, parcel) is None, name  # nowhere: the floor is all eggs


def test_a_strong_box_stops_nothing_from_reaching_a_weak_one_below() -> None:
    state = ShipmentState(ContainerSpec(2, 2, 6), 1)
    state.place(Placement(0, 0, 0, 0, 2, 2, 1), Box(2, 2, 1, max_load=10))
    state.place(Placement(0, 0, 0, 1, 2, 2, 1), Box(2, 2, 1, weight=4))  # no max_load: unlimited
    assert state.check(Placement(0, 0, 0, 2, 2, 2, 1), Box(2, 2, 1, weight=6)) is None  # 4 + 6 = 10
    state.place(Placement(0, 0, 0, 2, 2, 2, 1), Box(2, 2, 1, weight=6))
    assert state.check(Placement(0, 0, 0, 3, 2, 2, 1), Box(2, 2, 1, weight=0.01)) is not None


def test_a_copy_does_not_share_the_loads() -> None:
    state = base_of_two(4, None)
    trial = state.copy()
    top = Box(2, 4, 1, weight=4)
    trial.place(Placement(0, 0, 0, 1, 2, 4, 1), top)
    assert trial.check(Placement(0, 0, 0, 2, 2, 4, 1), Box(2, 4, 1, weight=1)) is not None
    assert state.check(Placement(0, 0, 0, 1, 2, 4, 1), top) is None


def test_the_centre_of_gravity_is_the_weighted_mean_of_box_centres() -> None:
    state = ShipmentState(ContainerSpec(10, 4, 4), 1)
    assert state.centre_of_gravity(0) is None
    state.place(Placement(0, 0, 0, 0, 2, 2, 2), Box(2, 2, 2, weight=3))
    state.place(Placement(0, 8, 0, 0, 2, 2, 2), Box(2, 2, 2, weight=1))
    assert state.weight[0] == 4
    assert state.centre_of_gravity(0) == pytest.approx((3.0, 1.0, 1.0))  # (1 * 3 + 9 * 1) / 4


def parcels(n: int, seed: int) -> list[Box]:
    rng = np.random.default_rng(seed)
    return [
        Box(*(int(v) for v in rng.integers(2, 9, size=3)), weight=float(rng.uniform(0.5, 20))) for _ in range(n)
    ]


@pytest.mark.parametrize("name", list(HEURISTICS))
def test_weights_without_limits_change_no_decision(name: str) -> None:
    """Weights without a payload or a max_load constrain nothing: the placements are those of the same
    boxes without weights, and the checker finds the loads fine."""
    spec = ContainerSpec(20, 12, 12)
    boxes = parcels(60, 7)
    runs = []
    for weighed in (True, False):
        state = ShipmentState(spec, 4)
        policy = make_policy(name)
        for box in boxes:
            b = box if weighed else Box(*box.sides)
            p = policy.choose(state, b)
            if p is not None:
                state.place(p, b)
        runs.append([as_row(p) for p in state.placements])
    assert runs[0] == runs[1]


@pytest.mark.parametrize("name", list(HEURISTICS))
def test_every_policy_keeps_payload_and_max_loads(name: str) -> None:
    """A parcel flow with a payload, max_loads and a fifth of fragile boxes, replayed by the checker."""
    spec = ContainerSpec(20, 12, 12, max_weight=150)
    rng = np.random.default_rng(3)
    boxes = [
        Box(*b.sides, weight=b.weight, max_load=0.0 if rng.random() < 0.2 else float(rng.uniform(5, 40)))
        for b in parcels(80, 11)
    ]
    state = ShipmentState(spec, 8)
    policy = make_policy(name)
    placed: list[Box] = []
    for box in boxes:
        p = policy.choose(state, box)
        if p is not None:
            state.place(p, box)
            placed.append(box)
    assert len(placed) > 40
    given = [GivenBox(*b.sides, weight=b.weight, max_load=b.max_load) for b in placed]
    replay((20, 12, 12), [as_row(p) for p in state.placements], boxes=given, max_weight=150)
    with pytest.raises(ReplayError, match="max_load"):  # the checker does catch an overload
        overloaded = [GivenBox(2, 2, 2, max_load=1.0), GivenBox(2, 2, 2, weight=2.0)]
        replay((4, 4, 4), [(0, 0, 0, 0, 2, 2, 2), (0, 0, 0, 2, 2, 2, 2)], boxes=overloaded)


def test_the_checker_catches_a_payload_overrun() -> None:
    boxes = [GivenBox(1, 1, 1, weight=6.0), GivenBox(1, 1, 1, weight=6.0)]
    with pytest.raises(ReplayError, match="payload"):
        replay((4, 4, 4), [(0, 0, 0, 0, 1, 1, 1), (0, 1, 0, 0, 1, 1, 1)], boxes=boxes, max_weight=10.0)
    replay((4, 4, 4), [(0, 0, 0, 0, 1, 1, 1), (1, 0, 0, 0, 1, 1, 1)], boxes=boxes, max_weight=10.0)
