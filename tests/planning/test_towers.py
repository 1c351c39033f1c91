"""towers (service.planning.towers): kind-pure stacks for a few-kind flow into one container. Which flows
it serves (the kinds estimated from the boxes seen), a stack on the free top of the same kind, a new
tower on free floor by touching perimeter, every decision checked by the engine and the whole flow
replayed under the independent checker, and the same answer from the state alone."""

from __future__ import annotations

import math
import random

import pytest

from service.engine import Box, ContainerSpec, Placement, ShipmentState, warm_up
from service.planning import towers
from service.planning.forecast import Forecast
from tests.checker import GivenBox, replay
from tests.engine.helpers import as_row
from training.datasets import br_like_episodes, rs_episodes

TRUCK = ContainerSpec(120, 60, 60)
A = Box(40, 30, 20)
B = Box(30, 20, 20, vertical=frozenset({"height"}))


@pytest.fixture(scope="module", autouse=True)
def _warm() -> None:
    warm_up()


@pytest.mark.parametrize(("seen", "distinct"), [(10, 3), (40, 20), (200, 96), (6, 5)])
def test_estimated_kinds_inverts_the_expected_distinct_count(seen: int, distinct: int) -> None:
    k = towers.estimated_kinds(seen, distinct)
    assert k >= distinct
    assert k * (1.0 - math.exp(-seen / k)) == pytest.approx(distinct, abs=1e-6)


def test_no_repeat_estimates_unboundedly_many_kinds() -> None:
    assert towers.estimated_kinds(5, 5) == math.inf


def _state_after(spec: ContainerSpec, boxes: list[Box], max_containers: int = 1) -> ShipmentState:
    """Boxes placed side by side on the floor along x, then y (no policy involved)."""
    state = ShipmentState(spec, max_containers, "corners")
    x = y = 0
    for b in boxes:
        o = b.orientations[0]
        if x + o.dx > spec.length:
            x, y = 0, y + 40
        state.place(Placement(0, x, y, 0, o.dx, o.dy, o.dz, o.name), b)
        x += o.dx
    return state


def test_applies_to_a_repeating_flow_in_one_container_only() -> None:
    truck = ContainerSpec(587, 233, 220)
    few = [A, B, A, B, A, B]
    assert towers.applies(_state_after(truck, few))
    # too few boxes to judge, too few repeats, several containers: not served
    assert not towers.applies(_state_after(truck, few[: towers.FIRST_DECISIONS - 1]))
    assert not towers.applies(_state_after(truck, [A, B, Box(20, 20, 20), Box(21, 20, 20), A]))
    assert not towers.applies(_state_after(truck, few, max_containers=2))


def test_pct_rs_flows_are_not_served() -> None:
    # 10^3 bins of boxes with sides 1..5 (125 kinds): few of each kind fit one bin, so the gate stays
    # shut over whole episodes (to the first misfit) of a seed the tuning did not use
    for ep in rs_episodes(10, seed=7000):
        state = ShipmentState(ep.container, 1, "corners")
        for b in ep.boxes:
            assert not towers.applies(state)
            p = Forecast().choose(state, b)
            if p is None:
                break
            state.place(p, b)


def test_a_box_stacks_on_the_free_top_of_its_own_kind() -> None:
    state = _state_after(TRUCK, [A, B])
    p = towers.choose(state, A)
    assert p is not None
    first = state.placements[0]
    assert (p.x, p.y, p.z, p.dx, p.dy, p.dz) == (first.x, first.y, first.dz, first.dx, first.dy, first.dz)
    state.place(p, A)
    # the next A goes on top of that stack, the roof permitting (60 = 3 x 20)
    q = towers.choose(state, A)
    assert q is not None and (q.x, q.y, q.z) == (first.x, first.y, 2 * first.dz)
    state.place(q, A)
    # full: no level left under the roof, so a new tower on free floor
    r = towers.choose(state, A)
    assert r is not None and r.z == 0 and (r.x, r.y) != (first.x, first.y)
    assert state.check(r, A) is None


def test_a_covered_top_takes_no_stack() -> None:
    state = _state_after(TRUCK, [A])
    a = state.placements[0]
    # a B standing on the A's top covers part of it: the A's top is no longer free
    b = B.orientations[0]
    state.place(Placement(0, a.x, a.y, a.dz, b.dx, b.dy, b.dz, b.name), B)
    p = towers.choose(state, A)
    assert p is not None and p.z == 0


def test_a_new_tower_touches_the_most_perimeter() -> None:
    # one 40 x 30 A in the corner at x = y = 0 of the 120 x 60 truck; a B (30 x 20, upright, 20 high: any
    # stack of three fills the height) touches half its perimeter at (40, 0) or at (0, 30) lying along
    # x, and 70 % at (0, 30) turned to 20 x 30: the end wall, the A and the far wall
    state = _state_after(TRUCK, [A])
    p = towers.choose(state, B)
    assert p is not None
    assert (p.x, p.y, p.z, p.dx, p.dy, p.dz) == (0, 30, 0, 20, 30, 20)


def _truck_flow(seed: int) -> tuple[ContainerSpec, list[Box]]:
    ep = next(br_like_episodes(1, seed=seed))
    return ep.container, list(ep.boxes)


@pytest.mark.parametrize("support", ["corners", "full"])
def test_a_truck_online_replays_and_is_a_function_of_the_state(support: str) -> None:
    spec, boxes = _truck_flow(4100)
    state = ShipmentState(spec, 1, support)
    kept: list[int] = []
    by_towers = 0
    for i, b in enumerate(boxes):
        if towers.applies(state):
            t = towers.choose(state, b)
            # the same answer from a copy of the state (nothing kept between calls)
            assert t == towers.choose(state.copy(), b)
            by_towers += t is not None
        p = Forecast().choose(state, b)
        if p is None:
            continue
        state.place(p, b)
        kept.append(i)
    assert by_towers > len(kept) // 2
    given = [GivenBox(boxes[i].length, boxes[i].width, boxes[i].height, frozenset(boxes[i].vertical)) for i in kept]
    replay((spec.length, spec.width, spec.height), [as_row(p) for p in state.placements], support=support,
           max_containers=1, boxes=given)


def test_towers_pack_a_random_few_kind_truck_better_than_the_plan_alone(monkeypatch: pytest.MonkeyPatch) -> None:
    # three kinds of cartons in a random order, more than the truck holds: the towers' fill against
    # forecast's plan without them (towers off), on a flow no tuning used
    rng = random.Random(12)
    truck = ContainerSpec(300, 120, 110)
    kinds = [Box(50, 40, 30), Box(60, 35, 25), Box(45, 45, 50)]
    boxes = [rng.choice(kinds) for _ in range(200)]

    def fill() -> float:
        state = ShipmentState(truck, 1, "corners")
        for b in boxes:
            p = Forecast().choose(state, b)
            if p is not None:
                state.place(p, b)
        return state.fill

    with_towers = fill()
    monkeypatch.setattr(towers, "COPIES", math.inf)
    without = fill()
    assert with_towers > without
