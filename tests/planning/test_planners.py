"""The planners (service.planning): every answer is legal under the independent checker, the state
planned from is never changed, and each planner is at least as good as the policy alone by its own
criterion."""

from __future__ import annotations

import numpy as np
import pytest

from service.engine import Box, ContainerSpec, InvalidInput, Placement, ShipmentState, warm_up
from service.planning import LOOKAHEAD_K, candidates, lookahead, pick, plan_free, plan_given
from service.planning.planners import (
    DEEP_PICK_CELLS,
    FLAT_FIRST_BUFFER,
    FREE_ORDERINGS,
    FREE_RESTARTS,
    FREE_WORK,
    LOOKAHEAD_DEPTH,
    LOOKAHEAD_WIDE_CELLS,
    LOOKAHEAD_WIDE_K,
    NEXT_WEIGHT,
    PICK_NEXT,
    PICK_REGRET,
    PICK_ROLLOUTS,
    REGRET_BUFFER,
    REPEATED_FLOW,
    _greedy,
    _Overrun,
    _rollout,
    _value,
)
from service.policies import DeepestBottomLeft, FeatureScore, FirstFit, Policy, WallE, make_policy
from tests.checker import GivenBox, replay
from tests.engine.helpers import as_row, assert_unchanged, snapshot
from training.datasets import cut_episodes, parcel_episodes

SPEC = ContainerSpec(20, 15, 15)
POLICIES: dict[str, type[Policy]] = {"feature_score": FeatureScore, "walle": WallE, "first_fit": FirstFit}


@pytest.fixture(scope="module", autouse=True)
def _warm() -> None:
    warm_up()


def boxes(seed: int = 3) -> list[Box]:
    ep = next(iter(cut_episodes(1, seed=seed, n_containers=2, container=SPEC, max_containers=4, min_side=3,
                                max_side=8)))
    return list(ep.boxes)


def given(b: Box) -> GivenBox:
    return GivenBox(b.length, b.width, b.height, frozenset(b.vertical))


def started(policy: Policy, bs: list[Box], n: int) -> ShipmentState:
    state = ShipmentState(SPEC, 4, "corners")
    for b in bs[:n]:
        p = policy.choose(state, b)
        assert p is not None
        state.place(p)
    return state


def check_legal(state: ShipmentState, placed: list[tuple[Box, Placement]]) -> None:
    """The state's own placements then `placed`, replayed by the checker with their boxes."""
    rows = [as_row(p) for p in state.placements] + [as_row(p) for _, p in placed]
    box_list: list[GivenBox | None] = [None] * len(state.placements) + [given(b) for b, _ in placed]
    replay((SPEC.length, SPEC.width, SPEC.height), rows, support="corners", max_containers=4, boxes=box_list)


def rollout_value(policy: Policy, state: ShipmentState, p: Placement, upcoming: list[Box]) -> tuple[int, int, float]:
    trial = state.copy()
    trial.place(p)
    return _rollout(policy, trial, upcoming, 0.0 if p.score is None else p.score)


@pytest.mark.parametrize("name", list(POLICIES))
def test_lookahead_is_legal_leaves_the_state_and_rolls_out_no_worse(name: str) -> None:
    policy = POLICIES[name]()
    bs = boxes()
    for n in (0, 5, 12):
        state = started(policy, bs, n)
        before = snapshot(state)
        box, upcoming = bs[n], bs[n + 1 : n + 6]
        p = lookahead(policy, state, box, upcoming)
        assert_unchanged(state, before)
        assert p is not None
        check_legal(state, [(box, p)])
        assert p in candidates(policy, state, box, LOOKAHEAD_K)
        # without upcoming boxes it is the policy's own choice
        assert lookahead(policy, state, box, ()) == policy.choose(state, box)
        # its roll-out is at least as good as that of the policy's first choice
        first = policy.choose(state, box)
        assert first is not None

        assert rollout_value(policy, state, p, upcoming) >= rollout_value(policy, state, first, upcoming)


def test_lookahead_refuses_a_box_larger_than_the_container() -> None:
    state = ShipmentState(SPEC, 4, "corners")
    with pytest.raises(InvalidInput):
        lookahead(FeatureScore(), state, Box(30, 30, 30), [Box(2, 2, 2)])


@pytest.mark.parametrize("name", list(POLICIES))
def test_pick_places_one_buffered_box_legally(name: str) -> None:
    policy = POLICIES[name]()
    bs = boxes()
    state = started(policy, bs, 6)
    before = snapshot(state)
    buffer = bs[6:16]
    chosen = pick(policy, state, buffer, bs[16:20])
    assert_unchanged(state, before)
    assert chosen is not None and 0 <= chosen.index < len(buffer)
    check_legal(state, [(buffer[chosen.index], chosen.placement)])
    # a buffer of one is the policy's own choice
    one = pick(policy, state, [bs[6]])
    assert one is not None and (one.index, one.placement) == (0, policy.choose(state, bs[6]))


def test_pick_answers_none_when_no_buffered_box_fits() -> None:
    state = ShipmentState(ContainerSpec(2, 2, 2), 1, "corners")
    state.place(Placement(0, 0, 0, 0, 2, 2, 2))
    before = snapshot(state)
    assert pick(FeatureScore(), state, [Box(1, 1, 1), Box(1, 2, 1)]) is None
    assert_unchanged(state, before)


def test_pick_prefers_the_lower_level() -> None:
    # a 4 x 4 floor holds a 2 x 4 x 3 block on one half: the 2 x 4 x 1 slab goes onto the free half (z = 0)
    # (deepest-bottom-left, so that each box's own best placement is the lowest one whatever the weights)
    state = ShipmentState(ContainerSpec(4, 4, 4), 1, "none")
    state.place(Placement(0, 0, 0, 0, 2, 4, 3))
    upright = frozenset({"height"})
    high_only = Box(4, 4, 1, upright)  # fits only on top, at z = 3
    low = Box(2, 4, 1, upright)
    chosen = pick(DeepestBottomLeft(), state, [high_only, low], rollouts=1)
    assert chosen is not None and chosen.index == 1 and chosen.placement.z == 0


def test_a_wide_pick_takes_the_box_that_loses_most_by_waiting_and_leaves_the_best_next_pick() -> None:
    # a cut flow over several containers, a buffer of REGRET_BUFFER boxes: each pick is worked out here
    # from the public candidates. The key: an earlier container, then the best score plus PICK_REGRET
    # times its lead over the second best, then the lower z, the larger box. The PICK_NEXT best by that
    # key are each placed on a copy, and gain NEXT_WEIGHT times the best key's score part among the
    # other boxes ranked there (where that lies in the same container); no roll-out, as another container
    # may open. At least once the pick is not the key's best (the next pick decides), and at least once
    # the key's best is neither the best score's box alone nor the lowest box (the smaller buffers' pick).
    policy = FeatureScore()
    flow = boxes(5)
    state = ShipmentState(SPEC, 4, "corners")
    buffer, rest = flow[:REGRET_BUFFER], iter(flow[REGRET_BUFFER:])
    by_score_differs = by_level_differs = next_decides = False

    def key_of(ranked: list[Placement]) -> tuple[float, ...]:
        score = [float(p.score or 0.0) for p in ranked]
        regret = score[0] - score[1] if len(ranked) > 1 else 0.0
        return (-ranked[0].container, score[0] + PICK_REGRET * regret, -ranked[0].z, ranked[0].volume)

    for _ in range(30):
        assert state.repetition < REPEATED_FLOW  # cut pieces: a flow that does not repeat itself
        ranked = {i: r for i, b in enumerate(buffer) if (r := candidates(policy, state, b, 2))}
        key = {i: key_of(r) for i, r in ranked.items()}
        score = {i: float(r[0].score or 0.0) for i, r in ranked.items()}
        order = sorted(key, key=lambda i: (key[i], -i), reverse=True)
        value = {}
        for i in order[:PICK_NEXT]:
            trial = state.copy()
            trial.place(ranked[i][0], buffer[i])
            after = [key_of(r) for j, b in enumerate(buffer) if j != i and (r := candidates(policy, trial, b, 2))]
            follow = max(after) if after else None
            gain = NEXT_WEIGHT * follow[1] if follow is not None and follow[0] == key[i][0] else 0.0
            value[i] = (key[i][0], key[i][1] + gain)
        best = max(value, key=lambda i: (value[i], -order.index(i)))
        before = snapshot(state)
        chosen = pick(policy, state, buffer, rollouts=3)
        assert_unchanged(state, before)
        assert chosen is not None and (chosen.index, chosen.placement) == (best, ranked[best][0])
        next_decides |= best != order[0]
        by_score_differs |= order[0] != max(key, key=lambda i: (key[i][0], score[i], -i))
        by_level_differs |= order[0] != max(key, key=lambda i: (key[i][0], key[i][2], key[i][3], -i))
        check_legal(state, [(buffer[best], chosen.placement)])
        state.place(chosen.placement, buffer.pop(best))
        buffer.extend(b for b in [next(rest, None)] if b is not None)
    assert next_decides and by_score_differs and by_level_differs


def test_a_wide_pick_in_a_repeating_multi_container_flow_is_the_small_buffers_pick(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # four kinds over several containers (repetition past REPEATED_FLOW): a buffer of REGRET_BUFFER boxes
    # is picked from as a small buffer is (the same pick as with the regret threshold out of reach)
    from service.planning import planners

    kinds = [Box(6, 4, 3), Box(5, 5, 2), Box(7, 3, 3), Box(4, 4, 4)]
    flow = [kinds[i % 4] for i in range(120)]
    policy = FeatureScore()
    state = ShipmentState(SPEC, 4, "corners")
    for b in flow[:20]:
        p = policy.choose(state, b)
        assert p is not None
        state.place(p, b)
    assert state.repetition >= REPEATED_FLOW and state.max_containers > state.n_open
    buffer = flow[20 : 20 + REGRET_BUFFER]
    wide = pick(policy, state, buffer, flow[40:45])
    monkeypatch.setattr(planners, "REGRET_BUFFER", len(buffer) + 1)
    assert wide == pick(policy, state, buffer, flow[40:45])


@pytest.mark.parametrize("name", ["walle", "first_fit"])
def test_a_wide_pick_with_scores_that_do_not_compare_is_the_small_buffers_pick(
    name: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    # WallE's scores have units and first_fit has none: a buffer of REGRET_BUFFER boxes from a cut flow is
    # picked from as a small buffer is, pick after pick
    from service.planning import planners

    policy = POLICIES[name]()
    assert not getattr(policy, "comparable_scores", False) and FeatureScore().comparable_scores
    flow = boxes(5)
    state = ShipmentState(SPEC, 4, "corners")
    buffer, rest = flow[:REGRET_BUFFER], iter(flow[REGRET_BUFFER:])
    for _ in range(15):
        wide = pick(policy, state, buffer, rollouts=3)
        with monkeypatch.context() as m:
            m.setattr(planners, "REGRET_BUFFER", len(buffer) + 1)
            assert wide == pick(policy, state, buffer, rollouts=3)
        assert wide is not None
        state.place(wide.placement, buffer.pop(wide.index))
        buffer.extend(b for b in [next(rest, None)] if b is not None)


@pytest.fixture
def rollouts(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """The box count of each roll-out the planners make from now on (a spy on planners._rollout)."""
    from service.planning import planners

    made: list[int] = []

    def spy(policy: Policy, state: ShipmentState, bs: list[Box], score: float) -> tuple[int, int, float]:
        made.append(len(bs))
        return _rollout(policy, state, bs, score)

    monkeypatch.setattr(planners, "_rollout", spy)
    return made


def _buffered_picks(
    spec: ContainerSpec, flow: list[Box], steps: int, rollouts: list[int]
) -> tuple[list[tuple[Box, Placement]], list[list[int]]]:
    """Picks from a buffer of 10 in one container of `spec`: (the placements made, for each pick the box
    count of each roll-out it made, as the `rollouts` spy saw them)."""
    state = ShipmentState(spec, 1, "corners")
    buffer, rest = flow[:10], iter(flow[10:])
    placed: list[tuple[Box, Placement]] = []
    made: list[list[int]] = []
    for _ in range(steps):
        rollouts.clear()
        chosen = pick(FeatureScore(), state, buffer)
        if chosen is None:
            break
        made.append(list(rollouts))
        box = buffer.pop(chosen.index)
        state.place(chosen.placement, box)
        placed.append((box, chosen.placement))
        buffer.extend(b for b in [next(rest, None)] if b is not None)
    return placed, made


def test_a_pick_in_a_small_container_rolls_out_every_buffered_box_over_all_the_others(
    rollouts: list[int],
) -> None:
    # an RS-like flow in a 10 x 10 x 10 bin (100 cells <= DEEP_PICK_CELLS), a buffer of 10: each pick rolls
    # out every buffered box that fits somewhere, each over the 9 others (not PICK_ROLLOUTS over 5)
    rng = np.random.default_rng(11)
    flow = [Box(*(int(v) for v in rng.integers(1, 6, 3))) for _ in range(200)]
    spec = ContainerSpec(10, 10, 10)
    assert spec.cells <= DEEP_PICK_CELLS
    placed, made = _buffered_picks(spec, flow, 40, rollouts)
    assert len(placed) >= 30
    assert all(counts == [9] * len(counts) for counts in made)
    assert max(len(counts) for counts in made) == 10 and PICK_ROLLOUTS < 10
    replay((10, 10, 10), [as_row(p) for _, p in placed], support="corners", max_containers=1,
           boxes=[given(b) for b, _ in placed])


def test_a_pick_in_a_large_container_rolls_out_as_before(rollouts: list[int]) -> None:
    # the same in a 90 x 50 floor (4500 cells > DEEP_PICK_CELLS): PICK_ROLLOUTS roll-outs of
    # LOOKAHEAD_DEPTH boxes each
    rng = np.random.default_rng(11)
    flow = [Box(*(int(v) for v in rng.integers(8, 26, 3))) for _ in range(60)]
    spec = ContainerSpec(90, 50, 40)
    assert spec.cells > DEEP_PICK_CELLS
    placed, made = _buffered_picks(spec, flow, 12, rollouts)
    assert len(placed) == 12
    assert all(counts == [LOOKAHEAD_DEPTH] * PICK_ROLLOUTS for counts in made)


def _lookahead_rollouts(spec: ContainerSpec, n_containers: int, rollouts: list[int]) -> list[int]:
    """How many candidates each look-ahead of 5 rolls out (the `rollouts` spy's calls), over a flow of
    sides 2..5 in `spec`."""
    rng = np.random.default_rng(5)
    flow = [Box(*(int(v) for v in rng.integers(2, 6, 3))) for _ in range(40)]
    state = ShipmentState(spec, n_containers, "corners")
    made = []
    for n in range(20):
        rollouts.clear()
        p = lookahead(FeatureScore(), state, flow[n], flow[n + 1 : n + 6])
        assert p is not None
        made.append(len(rollouts))
        state.place(p, flow[n])
    return made


def test_a_lookahead_in_the_last_small_container_rolls_out_the_seeds_top_10(rollouts: list[int]) -> None:
    made = _lookahead_rollouts(ContainerSpec(10, 10, 10), 1, rollouts)
    assert max(made) == LOOKAHEAD_WIDE_K > LOOKAHEAD_K


def test_a_lookahead_rolls_out_lookahead_k_where_another_container_may_open_or_the_floor_is_large(
    rollouts: list[int],
) -> None:
    assert max(_lookahead_rollouts(ContainerSpec(10, 10, 10), 4, rollouts)) == LOOKAHEAD_K
    large = ContainerSpec(50, 45, 10)
    assert large.cells > LOOKAHEAD_WIDE_CELLS
    assert max(_lookahead_rollouts(large, 1, rollouts)) == LOOKAHEAD_K


def test_a_pick_under_support_none_places_flat_while_some_box_fits_flat() -> None:
    # an RS-like flow under "none", a buffer of 10 (>= FLAT_FIRST_BUFFER): every pick made while some
    # buffered box fits flat is legal under the corners rule too (the checker replays the whole
    # container under "corners")
    rng = np.random.default_rng(7)
    flow = [Box(*(int(v) for v in rng.integers(1, 6, 3))) for _ in range(300)]
    spec = ContainerSpec(10, 10, 10)
    state = ShipmentState(spec, 1, "none")
    corners_twin = ShipmentState(spec, 1, "corners")
    buffer, placed = flow[:10], []
    rest = iter(flow[10:])
    while True:
        flat_exists = pick(FeatureScore(), corners_twin, buffer) is not None
        chosen = pick(FeatureScore(), state, buffer)
        if chosen is None or not flat_exists:
            break
        box = buffer.pop(chosen.index)
        state.place(chosen.placement, box)
        corners_twin.place(chosen.placement, box)
        placed.append((box, chosen.placement))
        buffer.extend([b for b in [next(rest, None)] if b is not None])
    assert len(placed) > 20
    replay((10, 10, 10), [as_row(p) for _, p in placed], support="corners", max_containers=1,
           boxes=[given(b) for b, _ in placed])


def test_a_pick_under_support_none_bridges_a_gap_when_no_box_fits_flat() -> None:
    # a 2 x 1 x 2 container with a 1 x 1 x 1 box at x = 0: a 2 x 1 x 1 box kept upright fits only across
    # the step (corners at levels 1 and 0), which "none" allows and "corners" does not
    state = ShipmentState(ContainerSpec(2, 1, 2), 1, "none")
    state.place(Placement(0, 0, 0, 0, 1, 1, 1))
    bridge = Box(2, 1, 1, frozenset({"height"}))
    flat = state.copy()
    flat.support = state.support.parse("corners")
    buffer = [bridge] * FLAT_FIRST_BUFFER
    assert pick(FeatureScore(), flat, buffer) is None
    chosen = pick(FeatureScore(), state, buffer)
    assert chosen is not None and (chosen.placement.x, chosen.placement.z) == (0, 1)
    replay((2, 1, 2), [as_row(p) for p in state.placements] + [as_row(chosen.placement)], support="none",
           max_containers=1, boxes=[None, given(bridge)])


@pytest.mark.parametrize("name", list(POLICIES))
@pytest.mark.parametrize("planner", ["given", "free"])
def test_a_whole_order_is_executable_and_accounts_for_every_box(name: str, planner: str) -> None:
    policy = POLICIES[name]()
    bs = [*boxes(seed=5), Box(30, 1, 1)]  # the last one fits no container: unplaced
    state = ShipmentState(SPEC, 4, "corners")
    before = snapshot(state)
    plan = plan_given(policy, state, bs) if planner == "given" else plan_free(policy, state, bs)
    assert_unchanged(state, before)
    indices = [i for i, _ in plan.steps]
    assert sorted(indices + list(plan.unplaced)) == list(range(len(bs)))
    assert len(bs) - 1 in plan.unplaced
    if planner == "given":
        assert indices == sorted(indices)  # the listed sequence
    # the loading order replays: every box rests only on boxes loaded before it
    check_legal(state, [(bs[i], p) for i, p in plan.steps])
    assert plan.containers_used == 1 + max(p.container for _, p in plan.steps)
    volume = sum(bs[i].volume for i, _ in plan.steps)
    assert plan.fill == pytest.approx(volume / (plan.containers_used * SPEC.volume))


def test_a_free_order_is_the_best_of_its_orderings_then_climbs() -> None:
    policy = FeatureScore()
    bs = boxes(seed=7)
    state = ShipmentState(SPEC, 4, "corners")
    plan = plan_free(policy, state, bs, seconds=60.0)
    assert plan.orderings_tried == len(FREE_ORDERINGS)
    best_sorted = max(
        _value(_greedy(policy, state, bs, sorted(range(len(bs)), key=lambda i: key(bs[i]), reverse=True)))
        for _, key in FREE_ORDERINGS
    )
    assert _value(plan) >= best_sorted
    # then the hill climb: as many perturbations as its work allows, or stopped at the volume bound
    bound = -(-sum(b.volume for b in bs) // SPEC.volume)
    allowed = min(FREE_RESTARTS, FREE_WORK // len(bs))
    assert plan.perturbations_tried == allowed or (not plan.unplaced and plan.containers_used == bound)
    # its random numbers come from the boxes: the same order, the same plan
    again = plan_free(policy, state, bs, seconds=60.0)
    assert again.steps == plan.steps and again.perturbations_tried == plan.perturbations_tried
    # with no time at all, one pass still runs to the end: for these distinct boxes a build box by box
    quick = plan_free(policy, state, bs, seconds=0.0)
    assert (quick.blocks_tried, quick.orderings_tried, quick.perturbations_tried) == (1, 0, 0)
    assert len(quick.steps) + len(quick.unplaced) == len(bs)
    assert np.isfinite(quick.fill)


def test_a_free_order_minimises_the_cost_of_container_types() -> None:
    """16 boxes of 2x2x4: the cheapest type that holds a box (a 4x4x4 carton at 1) would take four cartons
    (cost 4); one 8x8x4 crate at 1.5 takes them all. The free order tries each type preferred."""
    carton = ContainerSpec(4, 4, 4, name="carton", cost=1.0)
    crate = ContainerSpec(8, 8, 4, name="crate", cost=1.5)
    state = ShipmentState(carton, 8, types=(carton, crate))
    boxes = [Box(2, 2, 4, vertical=frozenset({"height"})) for _ in range(16)]
    greedy = plan_given(make_policy("feature_score"), state, boxes)
    assert [greedy.state.types[k].name for k in greedy.state.kinds] == ["carton"] * 4
    plan = plan_free(make_policy("feature_score"), state, boxes, seconds=30)
    assert not plan.unplaced
    assert [plan.state.types[k].name for k in plan.state.kinds] == ["crate"] and plan.state.cost == 1.5
    assert state.n_open == 0  # planned on copies


def test_a_declared_sequence_is_kept_by_every_plan() -> None:
    carton = ContainerSpec(4, 4, 4, name="carton", cost=1.0)
    crate = ContainerSpec(8, 8, 4, name="crate", cost=1.5)
    state = ShipmentState(carton, 8, types=(carton, crate), sequence=(1, 0))
    boxes = [Box(2, 2, 4, vertical=frozenset({"height"})) for _ in range(24)]
    plan = plan_free(make_policy("first_fit"), state, boxes, seconds=30)
    assert [plan.state.types[k].name for k in plan.state.kinds][:2] == ["crate", "carton"]
    assert not plan.unplaced


def test_a_greedy_pass_past_its_stop_is_abandoned_and_one_within_it_is_the_plain_pass() -> None:
    # a free order whose first plan exists stops a further pass at the budget instead of overrunning it
    ep = next(iter(cut_episodes(1, seed=1000)))
    boxes = list(ep.boxes)[:60]
    state = ShipmentState(ep.container, ep.max_containers, "corners")
    order = list(range(len(boxes)))
    with pytest.raises(_Overrun):
        _greedy(FeatureScore(), state, boxes, order, None, 0.0)
    assert state.n_open == 0
    assert _greedy(FeatureScore(), state, boxes, order, None, float("inf")).steps == _greedy(
        FeatureScore(), state, boxes, order
    ).steps


def test_planners_rank_with_the_planning_view_and_a_lone_decision_is_the_policys() -> None:
    """On a pallet of new parcels feature_score decides alone over every cell (cells_new); a planner rolls
    out with planning() (the points). A pick ranks with it too, so its choices are FeatureScore(cells_new=0)'s.
    A look-ahead ranks the box in hand by the policy itself and, the view searching differently
    (`searches()`), keeps the first of those candidates unless a roll-out by the view places more volume
    or opens fewer containers. With nothing upcoming, or one box to pick from, it is the policy's choice."""
    ep = next(parcel_episodes(1, seed=4))
    fs, points = FeatureScore(), FeatureScore(cells_new=0)
    state = ShipmentState(ep.container, ep.max_containers)
    boxes = list(ep.boxes)
    alone_differs = 0

    def rolled_out(p: Placement, box: Box, rest: list[Box]) -> tuple[int, int]:
        trial = state.copy()
        trial.place(p, box)
        for b in rest:
            q = points.choose(trial, b)
            if q is not None:
                trial.place(q, b)
        return int(trial.packed_volume.sum()), -trial.n_open

    for n in range(40):
        box, rest = boxes[n], boxes[n + 1 : n + 6]
        assert (fs.searches(state, box), points.searches(state, box)) == ("cells", "points")
        ranked = fs.rank(state, box, LOOKAHEAD_K)
        best = max(range(len(ranked)), key=lambda i: (rolled_out(ranked[i], box, rest), -i))
        assert lookahead(fs, state, box, rest) == ranked[best]
        assert pick(fs, state, boxes[n : n + 4]) == pick(points, state, boxes[n : n + 4])
        own = fs.choose(state, box)
        assert lookahead(fs, state, box, ()) == own
        chosen = pick(fs, state, [box])
        assert chosen is not None and chosen.placement == own
        alone_differs += own != points.choose(state, box)
        state.place(own, box)  # type: ignore[arg-type]
    assert alone_differs > 0  # the two views do differ here
