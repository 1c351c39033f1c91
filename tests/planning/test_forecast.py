"""forecast (service.planning.forecast): feature_score following a block plan for the rest of a flow of a
few kinds into one container. Its decisions replay under the independent checker, come from the plan
where the flow is forecast, are a function of the history alone (a process with an empty memo answers
as the one that planned), and are feature_score's wherever the flow is not forecast."""

from __future__ import annotations

import math
from collections import Counter

import pytest

from service.engine import Box, ContainerSpec, Placement, ShipmentState, warm_up
from service.planning import forecast, towers
from service.planning.forecast import Forecast, forecast_boxes
from service.policies import FeatureScore
from tests.checker import GivenBox, replay
from tests.engine.helpers import as_row
from training.datasets import Episode, br_like_episodes, cut_episodes, rs_episodes

TRUCK = ContainerSpec(120, 60, 60)
KINDS = (Box(40, 30, 20), Box(30, 20, 20, vertical=frozenset({"height"})), Box(60, 20, 15))


@pytest.fixture(scope="module", autouse=True)
def _warm() -> None:
    warm_up()


@pytest.fixture
def no_towers(monkeypatch: pytest.MonkeyPatch) -> None:
    """Towers (towers.py) off: these small trucks are a flow they serve, and the test is about the plan."""
    monkeypatch.setattr(towers, "COPIES", math.inf)


def small_truck(n: int = 60, seed: int = 5) -> list[Box]:
    """A few SKUs in a random order, more than the truck holds."""
    import random

    rng = random.Random(seed)
    return [rng.choice(KINDS) for _ in range(n)]


def run(policy: Forecast | FeatureScore, spec: ContainerSpec, boxes: list[Box], max_containers: int = 1,
        support: str = "corners") -> tuple[ShipmentState, list[int], int]:
    """Online, a box that fits nowhere rejected: (state, indices placed, decisions the plan made)."""
    state = ShipmentState(spec, max_containers, support)
    placed: list[int] = []
    from_plan = 0
    for i, b in enumerate(boxes):
        if isinstance(policy, Forecast) and policy.follows(state, b) is not None:
            from_plan += 1
        p = policy.choose(state, b)
        if p is None:
            continue
        state.place(p, b)
        placed.append(i)
    return state, placed, from_plan


def check(spec: ContainerSpec, state: ShipmentState, boxes: list[Box], placed: list[int], support: str) -> None:
    given = [GivenBox(boxes[i].length, boxes[i].width, boxes[i].height, frozenset(boxes[i].vertical)) for i in placed]
    replay((spec.length, spec.width, spec.height), [as_row(p) for p in state.placements], support=support,
           max_containers=state.max_containers, boxes=given)


@pytest.mark.parametrize("support", ["corners", "full"])
def test_a_truck_of_a_few_kinds_follows_its_plan_and_replays(support: str) -> None:
    boxes = small_truck()
    state, placed, from_plan = run(Forecast(), TRUCK, boxes, support=support)
    check(TRUCK, state, boxes, placed, support)
    # past the first WARM placements most decisions are the plan's slots
    assert from_plan >= (len(placed) - forecast.WARM) // 2
    base, _, _ = run(FeatureScore(), TRUCK, boxes, support=support)
    assert [as_row(p) for p in state.placements] != [as_row(p) for p in base.placements]


def test_a_process_with_an_empty_memo_answers_as_the_one_that_planned() -> None:
    ep = next(iter(br_like_episodes(1, 2000, 5)))
    warm = Forecast()
    state = ShipmentState(ep.container, 1, "corners")
    asked = 0
    for n, b in enumerate(ep.boxes):
        p = warm.choose(state, b)
        # off the schedule too: the plan in force is rebuilt from its prefix of the history
        if n in (forecast.WARM + 3, forecast.WARM + forecast.EVERY + 5, 2 * forecast.WARM + 2 * forecast.EVERY + 1):
            assert Forecast().choose(state, b) == p
            asked += 1
        if p is not None:
            state.place(p, b)
    assert asked == 3


def _same_as_feature_score(ep: Episode, support: str = "corners") -> None:
    boxes = list(ep.boxes)
    ours, _, from_plan = run(Forecast(), ep.container, boxes, ep.max_containers, support)
    theirs, _, _ = run(FeatureScore(), ep.container, boxes, ep.max_containers, support)
    assert from_plan == 0
    assert ours.placements == theirs.placements


def test_several_containers_are_feature_scores() -> None:
    _same_as_feature_score(next(iter(cut_episodes(1, 3))))
    boxes = small_truck(80)
    _same_as_feature_score(Episode("two trucks", TRUCK, 2, tuple(boxes)))


def test_a_flow_of_new_boxes_is_feature_scores() -> None:
    ep = next(iter(rs_episodes(1, 4)))
    _same_as_feature_score(Episode(ep.name, ep.container, 1, ep.boxes), "none")


def test_a_box_of_unknown_kind_in_the_history_turns_the_forecast_off() -> None:
    boxes = small_truck(30)
    state = ShipmentState(TRUCK, 1, "corners")
    policy = Forecast()
    for n, b in enumerate(boxes[:20]):
        p = FeatureScore().choose(state, b)
        assert p is not None
        state.place(p) if n == 3 else state.place(p, b)  # the fourth without its box: kind unknown
    assert state.boxes[3] is None
    assert policy.follows(state, boxes[20]) is None
    assert policy.choose(state, boxes[20]) == FeatureScore().choose(state, boxes[20])


def test_the_forecast_keeps_the_mix_within_the_margin() -> None:
    state = ShipmentState(TRUCK, 1, "corners")
    a, b = KINDS[0], KINDS[2]
    placed = [a, a, a, b]
    for box in placed:
        p = FeatureScore().choose(state, box)
        assert p is not None
        state.place(p, box)
    out = forecast_boxes(state, 0.9)
    counts = Counter(out)
    assert set(counts) == {a, b}
    assert counts[a] == pytest.approx(3 * counts[b], abs=1)
    free = TRUCK.volume - int(state.packed_volume.sum())
    assert abs(sum(x.volume for x in out) - 0.9 * free) <= a.volume + b.volume
    # the box in hand counts among the kinds seen (a plan for a kind not placed yet)
    assert KINDS[1] in forecast_boxes(state, 0.9, KINDS[1])


def test_the_rank_and_the_planners_view_are_feature_scores() -> None:
    boxes = small_truck(40)
    state, _, _ = run(Forecast(), TRUCK, boxes[:25])
    policy, base = Forecast(), FeatureScore()
    assert policy.rank(state, boxes[30], 5) == base.rank(state, boxes[30], 5)
    assert policy.planning() == base.planning()


def test_bad_settings_are_refused() -> None:
    for kwargs in ({"warm": 0}, {"every": 0}, {"margin": 0.0}, {"margin": float("nan")}):
        with pytest.raises(ValueError):
            Forecast(**kwargs)  # type: ignore[arg-type]


def test_placements_keep_their_boxes_in_the_state() -> None:
    state = ShipmentState(TRUCK, 1, "corners")
    p = Placement(0, 0, 0, 0, 40, 30, 20, "lwh")
    state.place(p, KINDS[0])
    copy = state.copy()
    copy.place(Placement(0, 40, 0, 0, 40, 30, 20, "lwh"))
    assert state.boxes == [KINDS[0]] and copy.boxes == [KINDS[0], None]
    copy.place(Placement(0, 0, 30, 0, 40, 30, 20, "lwh"), KINDS[0])
    assert state.box_counts == {KINDS[0]: 1} and copy.box_counts == {KINDS[0]: 2}


def test_a_look_ahead_takes_the_ready_slot_and_replays() -> None:
    from service.planning import planners

    boxes = small_truck()
    policy = Forecast()
    state = ShipmentState(TRUCK, 1, "corners")
    placed: list[int] = []
    slots = 0
    for i, b in enumerate(boxes):
        slot = policy.follows(state, b)
        p = planners.lookahead(policy, state, b, boxes[i + 1 : i + 6])
        if slot is not None:
            assert p == slot  # the plan for the rest of the flow, not a roll-out, chose it
            slots += 1
        if p is not None:
            state.place(p, b)
            placed.append(i)
    assert slots >= (len(placed) - forecast.WARM) // 2
    check(TRUCK, state, boxes, placed, "corners")


def test_a_pick_takes_the_earliest_ready_slot_of_the_buffer() -> None:
    from service.planning import planners

    boxes = small_truck(40)
    state, _, _ = run(Forecast(), TRUCK, boxes[:20])
    policy = Forecast()
    buffer = list(KINDS)
    ready = [(s[0], i, s[1]) for i, b in enumerate(buffer) if (s := policy.planned(state, b, one_off=False))]
    assert ready  # the truck's plan holds a ready slot for some kind
    chosen = planners.pick(policy, state, buffer)
    assert chosen is not None
    _, i, p = min(ready)
    assert (chosen.index, chosen.placement) == (i, p)
    assert state.check(p, buffer[i]) is None
    # where the plan does not apply (two trucks), the pick is feature_score's
    two = ShipmentState(TRUCK, 2, "corners")
    assert planners.pick(policy, two, buffer) == planners.pick(FeatureScore(), two, buffer)


def test_a_base_other_than_feature_score_decides_what_the_plan_does_not() -> None:
    class Lowest(FeatureScore):
        """feature_score's candidates, the last of its top 3 taken: a base that decides differently."""

        def choose(self, state: ShipmentState, box: Box) -> Placement | None:
            ranked = self.rank(state, box, 3)
            return ranked[-1] if ranked else None

    boxes = small_truck()
    ours = Forecast(Lowest(), name="lowest")
    state, placed, from_plan = run(ours, TRUCK, boxes)
    check(TRUCK, state, boxes, placed, "corners")
    assert from_plan > 0 and ours.name == "lowest"
    # the plan is built the same whatever the base (builder: feature_score's view), so the first
    # scheduled plan's slots agree with the default's
    prefix = ShipmentState(TRUCK, 1, "corners")
    for p, b in zip(state.placements[: forecast.WARM], state.boxes[: forecast.WARM], strict=True):
        prefix.place(p, b)
    assert ours._plan(prefix, forecast.WARM) == Forecast()._plan(prefix, forecast.WARM)


def test_a_flow_of_many_small_boxes_is_planned_a_horizon_ahead(monkeypatch: pytest.MonkeyPatch) -> None:
    state = ShipmentState(TRUCK, 1, "corners")
    a, b = KINDS[0], KINDS[2]
    for box in (a, a, a, b):
        p = FeatureScore().choose(state, box)
        assert p is not None
        state.place(p, box)
    whole = forecast_boxes(state, 0.9)
    monkeypatch.setattr(forecast, "PLAN_BOXES", 8)
    ahead = forecast_boxes(state, 0.9)
    assert len(whole) > 8 and len(ahead) <= 8
    counts = Counter(ahead)
    assert counts[a] == pytest.approx(3 * counts[b], abs=1)  # the same proportions


def test_a_given_order_is_planned_for_the_rest_of_its_list(monkeypatch: pytest.MonkeyPatch, no_towers: None) -> None:
    from service.planning import planners

    # WARM boxes of one kind, then a kind not seen yet: a forecast from the kinds seen plans none of the
    # second kind, a copy bound to the order (`given`) plans its boxes, from the same state
    order = [KINDS[0]] * forecast.WARM + [KINDS[2]] * 12 + [KINDS[0]] * 6
    state, _, _ = run(Forecast(), TRUCK, order[: forecast.WARM])
    shared = Forecast()
    bound = shared.given(order)
    bound.offer(forecast.WARM)
    assert shared.planned(state, KINDS[2], one_off=False) is None
    slot = bound.planned(state, KINDS[2], one_off=False)
    assert slot is not None and state.check(slot[1], KINDS[2]) is None
    planned_kinds = Counter(kind for kind, _ in bound._plan(state, forecast.WARM))
    coming = Counter(order[forecast.WARM :])
    assert planned_kinds[KINDS[2]] >= 1 and all(n <= coming[kind] for kind, n in planned_kinds.items())
    # the shared policy is not bound: its plans stay forecasts, its memo holds nothing of the order
    assert shared.order is None and all(key[-1] is None for key in shared._memo)
    # the whole order through the planner: each box in its turn, replayed, the same plan twice
    offered: list[int] = []
    real_offer = Forecast.offer
    monkeypatch.setattr(Forecast, "offer", lambda self, i: (offered.append(i), real_offer(self, i))[1])
    plan = planners.plan_given(shared, ShipmentState(TRUCK, 1, "corners"), order)
    assert offered == list(range(len(order)))  # each decision knows which box of the list is in hand
    again = planners.plan_given(Forecast(), ShipmentState(TRUCK, 1, "corners"), order)
    assert plan.steps == again.steps
    assert [i for i, _ in plan.steps] == sorted(i for i, _ in plan.steps)
    placed = [i for i, _ in plan.steps]
    check(TRUCK, plan.state, order, placed, "corners")


def test_given_orders_follow_the_rest_of_the_list_where_a_forecast_would_not(no_towers: None) -> None:
    from service.planning import planners

    # the same trucks, the order given: a plan for the boxes still to come changes the decisions of a
    # forecast of them (the flow's mix is the same, the plans are not)
    boxes = small_truck(80, seed=7)
    plan = planners.plan_given(Forecast(), ShipmentState(TRUCK, 1, "corners"), boxes)
    unbound = Forecast()
    unbound.given = None  # type: ignore[assignment,method-assign]  # plan_given then forecasts as online
    forecasting = planners.plan_given(unbound, ShipmentState(TRUCK, 1, "corners"), boxes)
    assert plan.steps != forecasting.steps
    check(TRUCK, plan.state, boxes, [i for i, _ in plan.steps], "corners")


def test_a_given_order_pilots_its_plans_and_an_online_forecast_does_not(
    monkeypatch: pytest.MonkeyPatch, no_towers: None
) -> None:
    from service.planning import blocks, planners

    # each block build records its pilot: a given order's plans try GIVEN_PILOT blocks at each step while
    # at most GIVEN_PILOT_BOXES boxes are still to come, an online forecast's never
    pilots: list[tuple[int, int]] = []
    real_build = blocks.build

    def build(*args: object, **kwargs: object) -> object:
        pilots.append((len(args[2]), int(kwargs.get("pilot", 0))))  # type: ignore[arg-type, call-overload]
        return real_build(*args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(blocks, "build", build)
    boxes = small_truck(40, seed=3)
    run(Forecast(), TRUCK, boxes)
    assert pilots and all(pilot == 0 for _, pilot in pilots)
    pilots.clear()
    monkeypatch.setattr(forecast, "GIVEN_PILOT_BOXES", 25)
    planners.plan_given(Forecast(), ShipmentState(TRUCK, 1, "corners"), boxes)
    assert {pilot for n, pilot in pilots if n <= 25} == {forecast.GIVEN_PILOT}
    assert {pilot for n, pilot in pilots if n > 25} == {0}  # a longer rest: unpiloted


def test_a_given_order_past_its_deadline_is_decided_by_the_base() -> None:
    from service.planning import planners

    # with no time left the order's copy plans nothing: every box is the base's own decision, in turn
    boxes = small_truck(50, seed=11)
    late = planners.plan_given(Forecast(), ShipmentState(TRUCK, 1, "corners"), boxes, seconds=0.0)
    base, placed, _ = run(FeatureScore(), TRUCK, boxes)
    assert [i for i, _ in late.steps] == placed
    assert [as_row(p) for _, p in late.steps] == [as_row(p) for p in base.placements]
    # the same state and box in hand: a copy in time holds a slot for it, one past its deadline none
    n = forecast.WARM + 5
    state, _, _ = run(Forecast(), TRUCK, boxes[:n])
    timely, late_copy = Forecast().given(boxes), Forecast().given(boxes, deadline=0.0)
    timely.offer(n)
    late_copy.offer(n)
    assert timely.planned(state, boxes[n]) is not None
    assert late_copy.planned(state, boxes[n]) is None
    # in time, the same order is planned and packs differently
    planned = planners.plan_given(Forecast(), ShipmentState(TRUCK, 1, "corners"), boxes)
    assert [as_row(p) for _, p in planned.steps] != [as_row(p) for _, p in late.steps]
    check(TRUCK, late.state, boxes, [i for i, _ in late.steps], "corners")
