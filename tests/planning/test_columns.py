"""Column generation for free orders (service.planning.columns): its plans replay under the independent
checker in loading order and use every box once; choosing how many containers of each mix of kinds
by a linear and an integer programme reaches the volume bound where packing container after
container with the fullest mix does not."""

from __future__ import annotations

import math
import random
import time

import pytest

from service.engine import Box, ContainerSpec, ShipmentState, warm_up
from service.planning import columns, patterns, plan_free
from service.policies import FeatureScore
from tests.planning.test_blocks import legal
from tests.planning.test_patterns import FAR, fill_one

# thpack9's 17th problem's shapes and counts: 6.5 containers of boxes by volume
SHELF = ContainerSpec(30, 20, 30)
SHELF_ORDER = [Box(18, 10, 8)] * 28 + [Box(12, 14, 10)] * 37 + [Box(6, 10, 8)] * 30
# two kinds of a tuning problem (imm-like, seed 1000, #23): 10.5 containers of boxes by the relaxation
CRATE = ContainerSpec(45, 41, 43)
CRATE_ORDER = [Box(22, 12, 22)] * 47 + [Box(23, 20, 21)] * 42


@pytest.fixture(scope="module", autouse=True)
def _warm() -> None:
    warm_up()


def shuffled(boxes: list[Box], seed: int = 7) -> list[Box]:
    out = list(boxes)
    random.Random(seed).shuffle(out)
    return out


def volume_bound(spec: ContainerSpec, boxes: list[Box]) -> int:
    return math.ceil(sum(b.volume for b in boxes) / spec.volume)


def test_the_patterns_chosen_together_reach_the_volume_bound() -> None:
    bs = shuffled(SHELF_ORDER)
    state = ShipmentState(SHELF, 64, "corners")
    solved = columns.build(state, bs, FAR)
    assert solved is not None and not solved.left
    assert sorted(i for i, _ in solved.steps) == list(range(len(bs)))  # each box once
    assert solved.state.n_open == volume_bound(SHELF, bs) == 7
    legal(SHELF, "corners", bs, solved.steps, 64)
    assert state.n_open == 0  # the state planned from is unchanged
    # the container-after-container pilot over the planner's fills needs one more
    _, unplaced, after = patterns.build(state, bs, fill_one, FAR, FAR)
    assert not unplaced and after.n_open == 8


def test_the_integer_solution_meets_the_relaxation_rounded_up() -> None:
    bs = shuffled(CRATE_ORDER)
    state = ShipmentState(CRATE, 64, "corners")
    solved = columns.build(state, bs, FAR)
    assert solved is not None and not solved.left
    assert solved.state.n_open == math.ceil(solved.relaxation - 1e-9) == 11
    assert solved.columns >= 3  # the first layouts and at least one priced by the duals
    legal(CRATE, "corners", bs, solved.steps, 64)


def test_the_free_planner_keeps_the_column_plan_where_it_is_best() -> None:
    bs = shuffled(SHELF_ORDER, seed=11)
    plan = plan_free(FeatureScore(), ShipmentState(SHELF, 64, "corners"), bs, seconds=2.0)
    assert plan.columns_tried == 1
    assert plan.containers_used == 7 and not plan.unplaced
    legal(SHELF, "corners", bs, list(plan.steps), 64)


def test_open_containers_stay_and_the_new_ones_follow_them() -> None:
    state = ShipmentState(SHELF, 64, "corners")
    first = Box(18, 10, 8)
    p = FeatureScore().choose(state, first)
    assert p is not None
    state.place(p, first)
    bs = shuffled(SHELF_ORDER)
    solved = columns.build(state, bs, FAR)
    assert solved is not None and not solved.left
    assert solved.state.placements[0] == p  # the open container is kept as it was
    assert state.n_open == 1 and len(state.placements) == 1
    legal(SHELF, "corners", [first, *bs], [(0, p), *[(i + 1, q) for i, q in solved.steps]], 64)


def test_too_few_containers_leave_boxes_over_and_a_past_deadline_gives_none() -> None:
    bs = shuffled(SHELF_ORDER)
    solved = columns.build(ShipmentState(SHELF, 5, "corners"), bs, FAR)
    assert solved is not None and solved.state.n_open == 5 and solved.left
    assert [bs[i].volume for i in solved.left] == sorted((bs[i].volume for i in solved.left), reverse=True)
    placed = [i for i, _ in solved.steps]
    assert len(placed) == len(set(placed)) and not set(placed) & set(solved.left)
    assert len(placed) + len(solved.left) == len(bs)
    legal(SHELF, "corners", bs, solved.steps, 5)
    assert columns.build(ShipmentState(SHELF, 64, "corners"), bs, time.perf_counter() - 1) is None
