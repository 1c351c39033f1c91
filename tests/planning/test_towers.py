"""towers (service.planning.towers): kind-pure stacks for a few-kind flow into one container. Which flows
it serves (the kinds estimated from the boxes seen, kept once it admits; a container of many boxes from
the first repeat, unless the distinct count is implausible), a stack on the free top of the same kind, a
box across two closed tops of one level, a new tower on free floor by touching perimeter, every decision
checked by the engine and the whole flow replayed under the independent checker, and the same answer
from the state alone."""

from __future__ import annotations

import math
import random

import pytest

from service.engine import Box, ContainerSpec, Placement, ShipmentState, warm_up
from service.planning import towers
from service.planning.forecast import Forecast
from service.policies import make_policy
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
    assert not towers.applies(_state_after(truck, few, max_containers=2))  # several containers: not served
    # too few boxes to judge, or no repeat, in a container of 60 As (too small for the provisional route)
    pallet = ContainerSpec(200, 120, 60)
    assert towers.applies(_state_after(pallet, few))
    assert not towers.applies(_state_after(pallet, few[: towers.FIRST_DECISIONS - 1]))
    assert not towers.applies(_state_after(pallet, [A, B, Box(20, 20, 20), Box(21, 20, 20), Box(22, 20, 20)]))


def test_one_repeat_admits_a_flow_only_where_the_container_holds_many_boxes() -> None:
    # five boxes, one repeat: too few repeats for the kinds estimate; the truck holds hundreds of them
    # (MANY_BOXES' route), a 160 x 80 x 60 container a few dozen (no route)
    flow = [A, B, Box(20, 20, 20), Box(21, 20, 20), A]
    big = _state_after(ContainerSpec(587, 233, 220), flow)
    assert towers._many_boxes(big.container.volume, 5, dict(big.box_counts)) >= towers.MANY_BOXES
    assert towers.applies(big)
    small = _state_after(ContainerSpec(160, 80, 60), flow)
    assert towers._many_boxes(small.container.volume, 5, dict(small.box_counts)) < towers.MANY_BOXES
    assert not towers.applies(small)


def test_the_provisional_route_serves_a_big_container_from_its_third_box_until_the_gate_judges() -> None:
    # no repeat: the gate cannot judge, but the truck holds hundreds of the largest box seen
    truck = ContainerSpec(587, 233, 220)
    distinct = [Box(40 + i, 30, 20) for i in range(12)]
    assert not towers.applies(_state_after(truck, distinct[:1]))  # the second box: one box is too little to go by
    for n in range(towers.PROVISIONAL_FIRST, towers.PROVISIONAL_DECISIONS):
        assert towers.applies(_state_after(truck, distinct[:n]))
    # ten placements and still no repeat: the provisional route ends (the gate shuts on no repeat)
    assert not towers.applies(_state_after(truck, distinct[: towers.PROVISIONAL_DECISIONS]))
    # a pick from a buffer placed the boxes it preferred: the route does not judge by them
    assert not towers.applies(_state_after(truck, distinct[:3]), sample=False)


def test_the_provisional_route_goes_by_the_largest_box_seen() -> None:
    # a 10^3 bin holds 1000 unit cubes but 8 boxes of 5 x 5 x 5: with one of them seen, no route
    bin_ = ContainerSpec(10, 10, 10)
    small = ShipmentState(bin_, 1, "corners")
    small.place(Placement(0, 0, 0, 0, 1, 1, 1, Box(1, 1, 1).orientations[0].name), Box(1, 1, 1))
    small.place(Placement(0, 1, 0, 0, 1, 2, 1, Box(1, 2, 1).orientations[0].name), Box(1, 2, 1))
    assert towers._largest_fit(small, towers._index(small)) >= towers.LARGEST_BOXES
    assert towers.applies(small)
    small.place(Placement(0, 3, 0, 0, 5, 5, 5, Box(5, 5, 5).orientations[0].name), Box(5, 5, 5))
    assert towers._largest_fit(small, towers._index(small)) == 8.0
    assert not towers.applies(small)


def test_the_many_boxes_route_shuts_on_too_many_distinct_kinds() -> None:
    # 120 kinds in 121 boxes, one repeat: the truck holds three boxes each of about 270 kinds of this
    # mean volume, and 121 draws from 270 kinds show about 98 (a few more at 2 deviations), not 120
    kinds = [Box(40 + i % 40, 30 + i // 40, 20) for i in range(120)]
    state = ShipmentState(ContainerSpec(587, 233, 220), 1, "corners")
    first_fit = make_policy("first_fit")
    for b in [*kinds, kinds[0]]:
        p = first_fit.choose(state, b)
        assert p is not None
        state.place(p, b)
    n, distinct = len(state.boxes), len(state.box_counts)
    assert n - distinct == 1
    kinds_room = state.container.volume / (sum(b.volume for b in state.boxes) / n) / towers.COPIES
    assert distinct > towers._plausible_distinct(n, kinds_room, towers.PLAUSIBLE_SIGMAS)
    assert not towers.applies(state)


@pytest.mark.parametrize(("n", "kinds"), [(10, 20.0), (30, 36.7), (100, 433.0), (8, 1.5)])
def test_plausible_distinct_is_the_occupancy_mean_plus_two_deviations(n: int, kinds: float) -> None:
    # against a simulation of n draws from `kinds` equally likely kinds (an integer count, rounded)
    rng = random.Random(3)
    k = max(1, round(kinds))
    counts = [len({rng.randrange(k) for _ in range(n)}) for _ in range(4000)]
    mean = sum(counts) / len(counts)
    sd = math.sqrt(sum((c - mean) ** 2 for c in counts) / len(counts))
    assert towers._plausible_distinct(n, float(k), 2.0) == pytest.approx(mean + 2 * sd, abs=0.15)
    assert towers._plausible_distinct(n, 0.5, 2.0) == 0.0


def test_once_admitted_a_flow_stays_served_as_new_kinds_come() -> None:
    # six boxes of two kinds admit the flow by the kinds estimate; after ten new kinds neither the
    # estimate nor MANY_BOXES' route would admit it, but the towers standing keep being served
    spec = ContainerSpec(300, 200, 60)
    state = _state_after(spec, [A, B, A, B, A, B])
    assert towers.applies(state)
    for i in range(10):
        b = Box(50 + i, 40, 30)
        at = Placement(0, 60 * (i % 5), 100 + 45 * (i // 5), 0, b.length, b.width, b.height, b.orientations[0].name)
        state.place(at, b)
    n, counts = len(state.boxes), dict(state.box_counts)
    assert not towers._estimate_admits(spec.volume, n, sum(b.volume for b in state.boxes), counts)
    assert towers._many_boxes(spec.volume, n, counts) < towers.MANY_BOXES
    assert towers.applies(state)
    assert towers.applies(state.copy())  # kept from the placements alone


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


def test_a_box_bridges_two_closed_tops_of_one_level() -> None:
    # two towers of a 35-high kind C side by side, each closed (35 + 35 > 60, the roof): a 40 x 50 top
    # at level 35 that a flat 45 x 35 x 20 D spans, though it fits within neither 40 x 25 top
    c = Box(40, 25, 35, vertical=frozenset({"height"}))
    d = Box(45, 35, 20, vertical=frozenset({"height"}))
    state = ShipmentState(TRUCK, 1, "corners")
    for y in (0, 25):
        state.place(Placement(0, 0, y, 0, 40, 25, 35, c.orientations[0].name), c)
    assert towers._on_closed_top(state, d, [0, 1]) is None
    p = towers._across_closed_tops(state, d, [0, 1])
    assert p is not None and p.z == 35 and p.x == 0 and p.y < 25 < p.y + p.dy
    assert state.check(p, d) is None


def test_a_bridge_covers_no_open_tower() -> None:
    # a closed C tower beside five levels of a 7-high kind G, also at 35 but open (35 + 7 <= 60): D
    # would cover the G's free top, so it does not go there
    c = Box(40, 25, 35, vertical=frozenset({"height"}))
    g = Box(40, 25, 7, vertical=frozenset({"height"}))
    d = Box(45, 35, 20, vertical=frozenset({"height"}))
    state = ShipmentState(TRUCK, 1, "corners")
    state.place(Placement(0, 0, 0, 0, 40, 25, 35, c.orientations[0].name), c)
    for level in range(5):
        state.place(Placement(0, 0, 25, 7 * level, 40, 25, 7, g.orientations[0].name), g)
    assert towers._across_closed_tops(state, d, [0, 5]) is None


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


def test_a_kind_of_few_copies_to_come_stands_on_a_tall_side() -> None:
    # a 29 x 28 x 10 E: flat, six fill the 60-high truck; on its 29 side, two fill 58. After one 60 x 60
    # x 30 box, the flow's mean volume leaves four boxes a kind to come (432000 / 108000): four flat Es
    # stand 40 high, so E stands on end; after a 10-cm cube, hundreds: flat
    e = Box(29, 28, 10)
    few = _state_after(TRUCK, [Box(60, 60, 30)])
    assert towers._copies_to_come(few, e, towers._index(few)) == pytest.approx(4.0)
    p = towers.choose(few, e)
    assert p is not None and p.z == 0 and p.dz in (28, 29)
    many = _state_after(TRUCK, [Box(10, 10, 10)])
    q = towers.choose(many, e)
    assert q is not None and q.z == 0 and q.dz == 10
    # in a pick the placed boxes are the ones it preferred, not a sample of the flow: a full stack's share
    r = towers.choose(few, e, sample=False)
    assert r is not None and r.z == 0 and r.dz == 10


@pytest.mark.parametrize(
    ("dz", "copies", "share"), [(10, 6.0, 1.0), (10, 4.0, 40 / 60), (29, 2.0, 58 / 60), (10, 0.4, 10 / 60)]
)
def test_kind_share_counts_the_copies_to_come(dz: int, copies: float, share: float) -> None:
    assert towers._kind_share(dz, 60, copies) == pytest.approx(share)
