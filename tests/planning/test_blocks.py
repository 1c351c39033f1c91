"""Block building for free orders (service.planning.blocks): every plan replays under the independent
checker in its loading order, uses every box once, and packs repeated boxes as a unit where the
one-box-at-a-time greedy cannot see that they repeat."""

from __future__ import annotations

import random
import sys
from pathlib import Path

import numpy as np
import pytest

from service.engine import Box, ContainerSpec, ShipmentState, Support, warm_up
from service.planning import blocks, plan_free
from service.planning.planners import BLOCK_RESTARTS, DISTINCT_MAX, DISTINCT_WAYS, FREE_ORDERINGS, _greedy
from service.policies import FeatureScore, FirstFit, WallE
from tests.checker import GivenBox, replay
from tests.engine.helpers import as_row
from training.datasets import cut_episodes, episodes

# the IMM problem that showed it (thpack9, the 10th): two of these fit a 40 x 36 x 52 container side by
# side on their 20 x 40 sides, one alone when it stands on its 32 x 20 side as the policy puts it
TRUCK = ContainerSpec(40, 36, 52)
SLAB = Box(40, 32, 20)


@pytest.fixture(scope="module", autouse=True)
def _warm() -> None:
    warm_up()


def legal(spec: ContainerSpec, support: str, boxes: list[Box], steps: list, max_containers: int) -> None:
    rows = [as_row(p) for _, p in steps]
    given = [GivenBox(boxes[i].length, boxes[i].width, boxes[i].height, frozenset(boxes[i].vertical)) for i, _ in steps]
    replay((spec.length, spec.width, spec.height), rows, support=support, max_containers=max_containers, boxes=given)


def test_repeated_boxes_go_in_as_blocks_where_the_greedy_wastes_containers() -> None:
    bs = [SLAB] * 6
    state = ShipmentState(TRUCK, 8, "corners")
    greedy = _greedy(FeatureScore(), state, bs, list(range(6)))
    # the policy alone wastes containers: one slab per container for the kernel's terms alone, and
    # still more than two a container with the dead-gap terms (they see the 20 cm side repeat)
    assert greedy.containers_used >= 4
    # a block build alone packs them two a container (the free planner's column generation also does)
    steps, unplaced, after = blocks.build(FeatureScore(), state, bs, *DISTINCT_WAYS[0])
    assert after.n_open == 3 and not unplaced
    legal(TRUCK, "corners", bs, steps, 8)
    plan = plan_free(FeatureScore(), state, bs, seconds=5.0)
    assert plan.containers_used == 3 and not plan.unplaced
    legal(TRUCK, "corners", bs, list(plan.steps), 8)


@pytest.mark.parametrize("order", blocks.ANCHOR_ORDERS)
@pytest.mark.parametrize("score", [name for name, _ in blocks.BLOCK_SCORES])
@pytest.mark.parametrize("support", ["corners", "full", "none"])
def test_every_build_replays_and_places_each_box_once(order: str, score: str, support: str) -> None:
    ep = next(iter(episodes("br-like", 1, 2000)))
    bs = list(ep.boxes)
    scoring = dict(blocks.BLOCK_SCORES)[score]
    state = ShipmentState(ep.container, 3, support)
    steps, unplaced, after = blocks.build(FirstFit(), state, bs, order, scoring)
    assert state.n_open == 0  # the state built from is unchanged
    placed = [i for i, _ in steps]
    assert sorted(placed + unplaced) == list(range(len(bs)))
    assert after.n_open >= 1 and after.packed_volume.sum() == sum(bs[i].volume for i in placed)
    legal(ep.container, support, bs, steps, 3)


@pytest.mark.parametrize("order", ["level", "wall"])
@pytest.mark.parametrize("support", ["corners", "none"])
def test_piloted_builds_replay_and_place_each_box_once(order: str, support: str) -> None:
    ep = next(iter(episodes("br-like", 1, 2000)))
    bs = list(ep.boxes)
    state = ShipmentState(ep.container, 1, support)
    steps, unplaced, after = blocks.build(FeatureScore(), state, bs, order, blocks.BLOCK_SCORES[0][1], None, 3)
    assert state.n_open == 0
    placed = [i for i, _ in steps]
    assert sorted(placed + unplaced) == list(range(len(bs)))
    assert after.packed_volume.sum() == sum(bs[i].volume for i in placed)
    legal(ep.container, support, bs, steps, 1)


def test_the_pilot_packs_more_than_the_plain_build() -> None:
    # BR-like instances of a tuning seed, one container: each step's block chosen by what the container
    # then holds, rather than by its own score (measured on these six: 85.5 -> 90.8 % on average)
    score = blocks.BLOCK_SCORES[0][1]
    plain, piloted = [], []
    for ep in episodes("br-like", 6, 2000):
        state = ShipmentState(ep.container, 1, "corners")
        plain.append(blocks.build(FeatureScore(), state, list(ep.boxes), "wall", score)[2].fill)
        piloted.append(blocks.build(FeatureScore(), state, list(ep.boxes), "wall", score, None, 3)[2].fill)
    assert sum(piloted) / 6 >= sum(plain) / 6 + 0.02
    assert sum(b > a for a, b in zip(plain, piloted, strict=True)) >= 5


def test_past_its_deadline_a_piloted_build_is_the_plain_one() -> None:
    ep = next(iter(episodes("br-like", 1, 2002)))
    state = ShipmentState(ep.container, 1, "corners")
    score = blocks.BLOCK_SCORES[0][1]
    plain = blocks.build(FeatureScore(), state, list(ep.boxes), "level", score)[0]
    late = blocks.build(FeatureScore(), state, list(ep.boxes), "level", score, None, 3, deadline=0.0)[0]
    assert late == plain


def test_free_orders_of_one_containers_worth_try_piloted_builds() -> None:
    ep = next(iter(episodes("br-like", 1, 2003)))
    plan = plan_free(FeatureScore(), ShipmentState(ep.container, 1, "corners"), list(ep.boxes), seconds=30.0)
    assert plan.piloted_tried >= 1 and plan.patterns_tried == 0
    legal(ep.container, "corners", list(ep.boxes), list(plan.steps), 1)


def test_randomised_restarts_replay_and_repeat_with_the_same_seed() -> None:
    ep = next(iter(episodes("br-like", 1, 2001)))
    bs = list(ep.boxes)
    state = ShipmentState(ep.container, 2, Support.CORNERS)
    score = blocks.BLOCK_SCORES[0][1]
    a = blocks.build(WallE(), state, bs, "level", score, random.Random(5))
    b = blocks.build(WallE(), state, bs, "level", score, random.Random(5))
    assert a[0] == b[0]
    legal(ep.container, "corners", bs, a[0], 2)


def test_a_build_continues_a_started_shipment_and_skips_what_fits_nowhere() -> None:
    state = ShipmentState(TRUCK, 2, "corners")
    first = FeatureScore().choose(state, SLAB)
    assert first is not None
    state.place(first, SLAB)
    bs = [Box(10, 10, 10)] * 12 + [Box(41, 10, 10, vertical=frozenset({"height"}))]
    steps, unplaced, after = blocks.build(FeatureScore(), state, bs, "level", blocks.BLOCK_SCORES[0][1])
    assert unplaced == [12]  # 41 cm along x in a 40 x 36 container, kept upright: no orientation fits
    assert len(steps) == 12 and after.n_open == 1  # the cubes fill the space beside and above the slab
    rows = [as_row(first)] + [as_row(p) for _, p in steps]
    given = [GivenBox(40, 32, 20, frozenset(SLAB.vertical))] + [GivenBox(10, 10, 10, frozenset(bs[0].vertical))] * 12
    replay((40, 36, 52), rows, support="corners", max_containers=2, boxes=given)


def test_orders_of_distinct_boxes_are_built_box_by_box_unless_weighed_or_too_many() -> None:
    bs = [Box(3 + i % 5, 2 + i % 7, 4 + i % 3) for i in range(10)]
    assert len(set(bs)) * 2 > len(bs)
    state = ShipmentState(ContainerSpec(20, 15, 15), 4, "corners")
    plan = plan_free(FeatureScore(), state, bs, seconds=5.0)
    assert plan.blocks_tried >= 1  # the first build always runs (the rest stop at the volume bound)
    legal(ContainerSpec(20, 15, 15), "corners", bs, list(plan.steps), 4)
    weighed = [Box(b.length, b.width, b.height, weight=1.0) for b in bs]
    assert plan_free(FeatureScore(), state, weighed, seconds=5.0).blocks_tried == 0
    many = [Box(1 + i % 13, 1 + (i // 13) % 13, 1 + i // 169) for i in range(DISTINCT_MAX + 1)]
    assert len(set(many)) == len(many)
    big = ShipmentState(ContainerSpec(60, 60, 60), 64, "corners")
    assert plan_free(FirstFit(), big, many, seconds=0.01).blocks_tried == 0


def test_a_cut_order_built_box_by_box_saves_a_container_over_the_sorted_greedy() -> None:
    # a cut order of the tuning seeds (10 containers' worth of guillotine pieces, 516 distinct-ish boxes):
    # each anchor's best box packs it into 11 containers, every sorted greedy pass of the policy into 12
    ep = next(iter(cut_episodes(1, 1000)))
    bs, policy = list(ep.boxes), FeatureScore()
    state = ShipmentState(ep.container, ep.max_containers, "corners")
    steps, unplaced, after = blocks.build(policy, state, bs, *DISTINCT_WAYS[0])
    assert not unplaced and after.n_open == 11
    legal(ep.container, "corners", bs, steps, ep.max_containers)
    for _, key in FREE_ORDERINGS:
        order = sorted(range(len(bs)), key=lambda i: key(bs[i]), reverse=True)
        assert _greedy(policy, state, bs, order).containers_used == 12


def _staircase(hm: np.ndarray, x: int, y: int, z: int) -> list[int]:
    """For each width w from (x, y): how far along x every row y..y+w-1 stays at level z, read cell by
    cell (the reference for blocks._runs_x); ends at the first width whose run is 0."""
    runs: list[int] = []
    while y + len(runs) < hm.shape[1]:
        row = y + len(runs)
        run = 0
        while x + run < hm.shape[0] and all(hm[x + run, r] == z for r in range(y, row + 1)):
            run += 1
        if run == 0:
            break
        runs.append(run)
    return runs


def _blocks_by_hand(runs: list[int], headroom: int, table: blocks._Table) -> list[tuple[int, int, int, int, int, int]]:
    """Every block on the flat region, enumerated kind, orientation, ny, nx: (kind index, orientation
    index, ny, nx, nz, stranded volume), each figure worked out from its definition (blocks.BlockScore):
    the region ny x nx copies cover and the strips and space they leave that no remaining box could use."""
    alive = [k for k, (_, left, _) in enumerate(table) if left]
    narrowest = min(table[k][2].narrowest for k in alive)
    lowest = min(table[k][2].lowest for k in alive)
    out = []
    for k in alive:
        copies = len(table[k][1])
        for o, (dx, dy, dz, _) in enumerate(table[k][2].extents):
            for ny in range(1, copies + 1):
                if ny * dy > len(runs):
                    break
                reach = runs[ny * dy - 1]  # how far along x the widths the block covers all stay level
                for nx in range(1, copies // ny + 1):
                    if nx * dx > reach:
                        break
                    nz = min(copies // (nx * ny), headroom // dz)
                    if nz < 1:
                        continue
                    wide = sum(1 for r in runs if r >= nx * dx)  # the widths as long as the block
                    side_x, side_y = reach - nx * dx, wide - ny * dy
                    strip = (side_x * ny * dy if 0 < side_x < narrowest else 0) + (
                        side_y * nx * dx if 0 < side_y < narrowest else 0)
                    above = headroom - nz * dz
                    stranded = strip * nz * dz + (above * nx * dx * ny * dy if 0 < above < lowest else 0)
                    out.append((k, o, ny, nx, nz, stranded))
    return out


def test_staircases_and_corners_of_random_top_views_are_the_cell_by_cell_ones() -> None:
    # levels 0..2 at random (rows that run further than the row before them included): every cell's
    # staircase and the corners of every sub-rectangle
    gen = np.random.default_rng(7)
    for _ in range(20):
        hm = gen.integers(0, 3, size=(9, 7)).astype(np.int32)
        hm[gen.integers(0, 9), :] = 1
        for x in range(9):
            for y in range(7):
                assert blocks._runs_x(hm, x, y, int(hm[x, y])).tolist() == _staircase(hm, x, y, int(hm[x, y]))
        x0, y0 = int(gen.integers(0, 9)), int(gen.integers(0, 7))
        x1, y1 = int(gen.integers(x0, 10)), int(gen.integers(y0, 8))
        expected = [(x, y, int(hm[x, y])) for x in range(x0, x1) for y in range(y0, y1)
                    if (x == 0 or hm[x - 1, y] != hm[x, y]) and (y == 0 or hm[x, y - 1] != hm[x, y])]
        assert blocks._corners(hm, x0, y0, x1, y1).tolist() == [list(c) for c in expected]


def test_the_block_kernels_agree_with_the_top_view_read_by_hand() -> None:
    # distinct boxes and repeated ones at the flat regions of started containers: the anchors, their
    # staircases and every block with its stranded volume equal what a cell-by-cell reading gives, and
    # _options' best are the best of those under each score (ties: the first enumerated)
    rng = random.Random(4)
    bs = [Box(rng.randint(2, 9), rng.randint(2, 9), rng.randint(2, 9)) for _ in range(60)] + [Box(3, 3, 3)] * 5
    bs += [Box(4, 2, 5)] * 9 + [Box(6, 5, 2, vertical=("height",))] * 7
    compared = 0
    for spec, first in ((ContainerSpec(30, 20, 20), 12), (ContainerSpec(17, 23, 11), 25)):
        state = ShipmentState(spec, 1, "corners")
        *_, after = blocks.build(FeatureScore(), state, bs[:first], "level", blocks.BLOCK_SCORES[0][1])
        hm = after.heights[0]
        table = blocks._shapes(after, blocks.copies_by_kind(bs[first:]))
        view = blocks._TopView(hm)
        corners = {(x, y): int(hm[x, y]) for x in range(spec.length) for y in range(spec.width)
                   if (x == 0 or hm[x - 1, y] != hm[x, y]) and (y == 0 or hm[x, y - 1] != hm[x, y])}
        assert view.corners == corners
        for x, y, z in view.anchors(set(), "level"):
            runs = view.runs(hm, x, y, z)
            assert runs.tolist() == _staircase(hm, x, y, z)
            by_hand = _blocks_by_hand(runs.tolist(), spec.height - z, table)
            found = blocks.block_counts(runs, spec.height - z, table.orientations, table.counts(), table.narrowest,
                                        table.lowest)
            rows = table.orientations[found[:, 0]]
            assert [(int(r[4]), int(r[3]), *map(int, f[1:])) for r, f in zip(rows, found, strict=True)] == by_hand
            for _, score in blocks.BLOCK_SCORES:
                ranked = sorted(
                    ((score(table[k][2].extents[o][0] * table[k][2].extents[o][1] * table[k][2].extents[o][2],
                            nx * ny * nz * table[k][2].extents[o][0] * table[k][2].extents[o][1]
                            * table[k][2].extents[o][2], lost), -i, k, o, nx, ny, nz)
                     for i, (k, o, ny, nx, nz, lost) in enumerate(by_hand)), reverse=True)
                for top in (1, 3, 8):
                    got = blocks._options(after, runs, z, table, score, top)
                    assert [(g[0], g[2], g[4:]) for g in got] == [
                        (r[0], table[r[2]][0], r[4:]) for r in ranked[:top]]
                    extents = [table[r[2]][2].extents[r[3]][3] for r in ranked[: len(got)]]
                    assert all((g[3] == e).all() for g, e in zip(got, extents, strict=True))
                    compared += bool(got)
    assert compared > 30


def test_gap_filling_skips_only_kinds_the_policy_would_not_place(monkeypatch: pytest.MonkeyPatch) -> None:
    # the top-view test before asking the policy changes no build: with it and without it, the same steps
    ep = next(iter(cut_episodes(1, 1001)))
    bs = list(ep.boxes)[:200]
    state = ShipmentState(ep.container, ep.max_containers, "corners")
    with_test = blocks.build(FeatureScore(), state, bs, "level", blocks.BLOCK_SCORES[0][1])[0]
    monkeypatch.setattr(blocks, "_rests_somewhere", lambda trial, kind, first: True)
    without = blocks.build(FeatureScore(), state, bs, "level", blocks.BLOCK_SCORES[0][1])[0]
    assert with_test == without


def test_free_orders_with_repeats_try_every_build_when_time_allows_and_stop_at_the_volume_bound() -> None:
    spec = ContainerSpec(20, 15, 15)
    # 7 x 6 x 6 in 20 x 15 x 15: 3 x 2 x 2 = 12 per container (by volume 17), so 30 need 3 where the
    # volume bound says 2: no plan reaches it and every build runs
    bs = [Box(7, 6, 6)] * 30
    state = ShipmentState(spec, 6, "corners")
    plan = plan_free(FeatureScore(), state, bs, seconds=60.0)
    assert plan.blocks_tried == len(blocks.ANCHOR_ORDERS) * len(blocks.BLOCK_SCORES) + BLOCK_RESTARTS
    assert plan.containers_used == 3 and not plan.unplaced
    again = plan_free(FeatureScore(), state, bs, seconds=60.0)
    assert again.steps == plan.steps
    legal(spec, "corners", bs, list(plan.steps), 6)
    # boxes that fill containers to their volume bound end the search at the first plan that does
    cubes = [Box(5, 5, 5)] * 36  # 3 x 4 x 3 per container: exactly 1 container
    quick = plan_free(FeatureScore(), ShipmentState(spec, 2, "corners"), cubes, seconds=60.0)
    assert quick.containers_used == 1 and quick.blocks_tried <= 1


def test_the_planning_benchmark_prints_the_repeated_boxes_rows() -> None:
    """tests/benchmarks/bench_planning.py's free orders of repeated boxes, in small."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    import bench_planning

    rows = bench_planning.repeated_rows("first_fit", [60], seed=0)
    table = [r for r in rows if r.startswith("| 60 |")]
    assert len(table) == 2  # budget 0 (one ordering) and the default budget
    quick, full = ([c.strip() for c in r.strip("|").split("|")] for r in table)
    assert quick[2:5] == ["0", "0", "1"]  # with no time, only the first block build
    assert int(full[2]) >= 1 and int(full[9]) <= int(quick[9])  # orderings tried too, never more containers


def test_the_warm_up_compiles_the_kernels_a_build_uses() -> None:
    # after planning.warm_up, a build (and a pilot's finish, whose top view is a copy) compiles nothing more:
    # the warm-up's argument types are the run-time ones, so a first plan does not wait for a compile
    from service import planning

    planning.warm_up()
    kernels_ = (blocks._runs_x, blocks._corners, blocks.block_counts, blocks._finish_volume)
    compiled = [len(k.signatures) for k in kernels_]
    assert all(compiled)
    ep = next(iter(episodes("br-like", 1, 1000)))
    state = ShipmentState(ep.container, ep.max_containers, "corners")
    blocks.build(FeatureScore(), state, list(ep.boxes), "level", blocks.BLOCK_SCORES[0][1], pilot=3)
    assert [len(k.signatures) for k in kernels_] == compiled


def _finish_by_hand(
    state: ShipmentState, hm: np.ndarray, dead: set[tuple[int, int, int]], table: blocks._Table, order: str,
    score: blocks.BlockScore, anchor: tuple[int, int, int], block: blocks.Block,
) -> int:
    """A pilot's finish as the plain build makes it, with the top view read afresh at every step: the
    block, then at the first live anchor (in the build's order) that takes one the best block there,
    until none does or no box is left."""
    lefts = {kind: left for kind, left, _ in table}
    volume = 0
    while True:
        kind, ext, nx, ny, nz = block
        (x, y, z), (dx, dy, dz) = anchor, (int(e) for e in ext)
        del lefts[kind][len(lefts[kind]) - nx * ny * nz:]
        volume += nx * ny * nz * dx * dy * dz
        hm[x: x + nx * dx, y: y + ny * dy] = z + nz * dz
        if not any(lefts.values()):
            return volume
        for at in blocks._TopView(hm).anchors(dead, order):
            found = blocks._best_block(state, blocks._runs_x(hm, *at), at[2], table, score)
            if found is not None:
                anchor, block = at, found
                break
            dead.add(at)
        else:
            return volume


@pytest.mark.parametrize("order", ["level", "wall"])
def test_a_pilots_finish_is_the_plain_build_on_the_top_view(order: str) -> None:
    # random top views (stacks dropped at random), random dead anchors (also some at levels since built
    # over), the first block one of the best three at the first anchor taking one: the kernel's volume
    # equals the plain build's, step for step, under both scores
    rng = random.Random(11)
    compared = 0
    for case in range(60):
        spec = ContainerSpec(rng.randint(12, 40), rng.randint(8, 30), rng.randint(10, 30))
        state = ShipmentState(spec, 1, "corners")
        hm = np.zeros((spec.length, spec.width), dtype=np.int32)
        dead: set[tuple[int, int, int]] = set()
        for _ in range(rng.randint(0, 12)):
            x, y = rng.randrange(spec.length), rng.randrange(spec.width)
            dx, dy = rng.randint(1, spec.length - x), rng.randint(1, spec.width - y)
            dead.add((x, y, int(hm[x, y])))
            hm[x: x + dx, y: y + dy] = min(spec.height, int(hm[x: x + dx, y: y + dy].max()) + rng.randint(1, 6))
        view = blocks._TopView(hm)
        dead |= set(rng.sample(view.anchors(set(), "level"), min(3, len(view.corners) // 3)))
        kinds = [Box(rng.randint(2, 12), rng.randint(2, 12), rng.randint(1, 9),
                     vertical=("height",) if rng.random() < 0.3 else ("length", "width", "height"))
                 for _ in range(rng.randint(1, 8))]
        boxes = [k for k in kinds for _ in range(rng.randint(1, 9))]
        for _, score in blocks.BLOCK_SCORES:
            table = blocks._shapes(state, blocks.copies_by_kind(boxes))
            for at in view.anchors(dead, order):
                options = blocks._best_blocks(state, view.runs(hm, *at), at[2], table, score, 3)
                if options:
                    break
            else:
                continue
            first = options[case % len(options)]
            mine = blocks._shapes(state, blocks.copies_by_kind(boxes))  # the same kinds, lists of its own
            expected = _finish_by_hand(state, hm.copy(), set(dead), mine, order, score, at, first)
            before = (hm.copy(), set(dead), table.counts())
            assert blocks._finish(state, hm.copy(), dead, table, order, score, at, first) == expected
            assert (hm == before[0]).all() and dead == before[1] and (table.counts() == before[2]).all()
            compared += 1
    assert compared > 80
