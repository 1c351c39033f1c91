"""Property tests: every policy x every support rule on small random shipments.

Each example runs a policy box by box, applies its placements with ShipmentState.place and then
replays all of them through tests/checker.py (orientations included). On the way, a brute-force
oracle (tests/engine/brute_force.py, no engine code) checks each decision:

- choose never changes the state;
- a box that fits no empty container in any allowed orientation raises InvalidInput;
- a new container is opened only when no open container has ANY feasible placement;
- None only when nothing fits in any open container and max_containers is reached;
- the choice is the one the policy's documented rule picks among all feasible placements
  (first fit / floor / column scan orders, dbl's and hm's keys, WallE's best S in both unit systems and
  feature_score's weighted features, with their tie-breaks and search spaces, then feature_score's
  re-ranking of its best by the dead gaps, worked out from the oracle's own record of the sides placed);
- WallE.rank: best first, sorted by the documented key, no duplicates, scores equal to S,
  exactly min(k, number of candidates) entries;
- the engine's heightmaps and search points equal the oracle's, and the checker's voxel columns;
- with weights (test_weighted_decisions_follow_the_rules): all of the above with the weight rules in
  "feasible" (the container's payload, every box's max_load, fragile boxes), the oracle filtering the
  anchors by its own load computation and the checker replaying payload and loads on its own.

Some examples start from a few boxes placed by hand into container 0 (anywhere feasible), so the
policies also meet layouts they would not build themselves (WallE's fallback from the search
points to every cell, for one).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from service.engine import DIMENSIONS, Box, ContainerSpec, InvalidInput, Placement, ShipmentState, kernels
from service.policies import (
    DEFAULT_ALPHAS,
    HEURISTICS,
    DeepestBottomLeft,
    FeatureScore,
    FirstFit,
    FloorBuilding,
    HeightmapMinimisation,
    Policy,
    WallE,
    WallESeed,
)
from service.policies.scored import REPEATED_POWER, REPEATED_SMALL
from service.policies.walle import FREE_ALPHAS
from tests.checker import GivenBox, replay
from tests.engine import brute_force as bf
from tests.engine.helpers import as_row, assert_unchanged, search_points, snapshot
from tests.engine.helpers import given as given_box

POLICIES: dict[str, Callable[[], Policy]] = {
    **{name: cls for name, cls in HEURISTICS.items()},
    "walle_cells": lambda: WallE(search="cells"),
    "walle_lined_up": lambda: WallE(containers="lined_up"),
    "walle_seed_cells": lambda: WallESeed(search="cells"),
    # the oracle models feature_score's weighted ranking (`FeatureScore.ranked`); the capacity re-ordering on
    # top of it is checked against a fill worked out by hand in test_feature_score_capacity.py
    "feature_score": lambda: FeatureScore(capacity=0),
    "feature_score_points": lambda: FeatureScore(cells_below=0, capacity=0),
}
SUPPORTS = ("corners", "full", "none")


@dataclass(frozen=True)
class Instance:
    container: tuple[int, int, int]
    max_containers: int
    boxes: tuple[Box, ...]
    preplaced: tuple[tuple[int, int, int, int, int], ...] = ()
    """(x, y, dx, dy, dz) tries placed into container 0 by hand before the policy runs (kept where
    feasible): layouts no policy would build, e.g. a first box away from the origin."""
    max_weight: float | None = None
    """The container's payload, kg."""


@st.composite
def instances(draw: st.DrawFn) -> Instance:
    length, width, height = (draw(st.integers(3, 12)) for _ in range(3))
    # a per-instance size cap: small caps give long shipments, large ones boxes that fit nowhere
    cap = draw(st.integers(max(1, min(length, width, height) // 2), max(length, width, height)))
    side = st.integers(1, cap)
    vertical = st.frozensets(st.sampled_from(DIMENSIONS), min_size=1)
    count = draw(st.integers(1, 30))
    boxes = [draw(st.builds(Box, side, side, side, vertical)) for _ in range(count)]
    tries = st.tuples(st.integers(0, length - 1), st.integers(0, width - 1), side, side, side)
    preplaced = draw(st.lists(tries, max_size=4))
    return Instance((length, width, height), draw(st.integers(1, 3)), tuple(boxes), tuple(preplaced))


KILOS = st.sampled_from([0.0, 0.5, 1.0, 2.0, 3.0, 4.5, 8.0])
"""Weights and limits on a half-kilo grid: loads then land exactly on a limit often."""


@st.composite
def weighted_instances(draw: st.DrawFn) -> Instance:
    """Small containers, boxes with weights, some max_loads (fragile among them), maybe a payload."""
    length, width, height = (draw(st.integers(3, 8)) for _ in range(3))
    side = st.integers(1, max(1, max(length, width, height) // 2))
    vertical = st.frozensets(st.sampled_from(DIMENSIONS), min_size=1)
    limit = st.one_of(st.none(), st.none(), KILOS)
    count = draw(st.integers(1, 24))
    boxes = [draw(st.builds(Box, side, side, side, vertical, KILOS, limit)) for _ in range(count)]
    max_weight = draw(st.one_of(st.none(), st.sampled_from([4.0, 10.0, 25.0])))
    return Instance((length, width, height), draw(st.integers(1, 3)), tuple(boxes), (), max_weight)


def search_space(policy: WallE | FeatureScore, oracle: bf.Oracle, extents: list[bf.Extent]) -> str:
    """The search space the policy's documented rule picks: WallE's is fixed; feature_score's depends on the
    anchors and, for a flow of new boxes, on the repetition so far (FeatureScore.cells_new)."""
    if isinstance(policy, FeatureScore):
        return policy.search_for(oracle_spec(oracle), len(extents), oracle.repetition)
    return policy.search_for(oracle_spec(oracle), len(extents))


def expected_choice(
    policy: Policy, oracle: bf.Oracle, extents: list[bf.Extent]
) -> tuple[list[bf.Candidate], bf.SortKey]:
    """The candidate set the policy's rule ranges over, and its sort key."""
    open_ = range(oracle.n_open)
    new = [oracle.n_open] if oracle.n_open < oracle.max_containers else []
    if isinstance(policy, WallE | FeatureScore):
        alphas = policy.score_weights
        if isinstance(policy, FeatureScore):  # documented: the repeated-flow offsets by repetition ** power
            dx, dy, dz = extents[0]
            small = oracle_spec(oracle).volume >= REPEATED_SMALL * dx * dy * dz
            weigh = oracle.repetition**REPEATED_POWER if small else 0.0
            alphas = tuple(w + weigh * policy.repeated.get(n, 0.0)
                           for n, w in zip(kernels.FEATURES, alphas, strict=True))
        key = bf.walle_key(not isinstance(policy, WallE) or policy.containers == "in_order")
        if search_space(policy, oracle, extents) == "points":
            found = oracle.point_candidates(extents, oracle.points, alphas)
            if not found:  # documented fallback: every cell of the open containers
                found = oracle.candidates(extents, open_, alphas)
                if found:
                    event("search points empty, a cell of an open container fits")
            if not found:
                found = oracle.point_candidates(extents, [(c, 0, 0) for c in new], alphas)
        else:
            found = oracle.candidates(extents, open_, alphas) or oracle.candidates(extents, new, alphas)
        if isinstance(policy, FeatureScore):
            return reranked(policy, oracle, extents, found, key)
        return found, key
    found = oracle.candidates(extents, open_) or oracle.candidates(extents, new)
    if isinstance(policy, DeepestBottomLeft):
        return found, bf.dbl_key
    if isinstance(policy, HeightmapMinimisation):
        return found, bf.hm_key(oracle)
    if isinstance(policy, FirstFit):
        return found, bf.first_fit_key
    if isinstance(policy, FloorBuilding):
        return found, bf.floor_key
    return found, bf.column_key


def reranked(
    policy: FeatureScore, oracle: bf.Oracle, extents: list[bf.Extent], found: list[bf.Candidate], key: bf.SortKey
) -> tuple[list[bf.Candidate], bf.SortKey]:
    """feature_score's documented re-ranking: its best `rerank` by the kernel key, each score less the
    dead gaps (above the box, to the far walls) that no row of the sides placed and the box's own fills,
    times the repetition; then containers in order, the adjusted score, the kernel's order on ties."""
    w_top, w_side = policy.weights.get("dead_top", 0.0), policy.weights.get("dead_side", 0.0)
    repetition = oracle.repetition
    if repetition == 0.0 or (w_top == 0.0 and w_side == 0.0):
        return found, key
    sides = oracle.sides | set(extents[0])
    dead_top, dead_side = w_top * repetition, w_side * repetition
    length, width, height = oracle.length, oracle.width, oracle.height
    best = sorted(found, key=key)[: policy.rerank]
    adjusted = []
    for k in best:
        dx, dy, dz = k.extent
        top, gx, gy = height - k.z - dz, length - k.x - dx, width - k.y - dy
        score = k.score - dead_top * (top - bf.longest_row(sides, top)) / height - dead_side * (
            (gx - bf.longest_row(sides, gx)) / length + (gy - bf.longest_row(sides, gy)) / width
        )
        adjusted.append(replace(k, score=score))
    order = sorted(range(len(adjusted)),
                   key=lambda i: (adjusted[i].c if policy.in_order else 0, -adjusted[i].score, i))
    result = [adjusted[i] for i in order]
    if result[0].where != best[0].where:
        event("the dead gaps changed feature_score's choice")
    position = {id(k): n for n, k in enumerate(result)}
    return result, lambda k: (position[id(k)],)


def oracle_spec(oracle: bf.Oracle) -> ContainerSpec:
    return ContainerSpec(oracle.length, oracle.width, oracle.height, None if np.isinf(oracle.max_weight) else
                         oracle.max_weight)


def check_rank(
    policy: WallE | FeatureScore, state: ShipmentState, box: Box, found: list[bf.Candidate], key: bf.SortKey
) -> None:
    k = 7
    ranked = policy.rank(state, box, k)
    spec = state.container
    names = [o.name for o in box.orientations if o.dx <= spec.length and o.dy <= spec.width and o.dz <= spec.height]
    expected = sorted(found, key=key)[:k]
    assert len(ranked) == min(k, len(found))
    assert len({(p.container, p.x, p.y, p.orientation) for p in ranked}) == len(ranked), "duplicates in top-k"
    for p, e in zip(ranked, expected, strict=True):
        assert as_row(p) == e.where
        assert p.orientation == names[e.o]
        assert p.score == e.score


def run_shipment(policy: Policy, inst: Instance, support: str) -> None:
    spec = ContainerSpec(*inst.container, inst.max_weight)
    state = ShipmentState(spec, inst.max_containers, support)
    oracle = bf.Oracle(inst.container, inst.max_containers, support, inst.max_weight)
    rows: list[tuple[int, ...]] = []
    placed_boxes: list[GivenBox | None] = []
    for x, y, dx, dy, dz in inst.preplaced:
        z = oracle.rest(0, x, y, (dx, dy, dz))
        if z >= 0:
            state.place(Placement(0, x, y, z, dx, dy, dz))
            oracle.apply(0, x, y, z, dx, dy, dz)
            rows.append((0, x, y, z, dx, dy, dz))
            placed_boxes.append(None)
    for box in inst.boxes:
        extents = [e for e in bf.orientations(box.length, box.width, box.height, box.vertical) if oracle.fits_empty(e)]
        before = snapshot(state)
        if inst.max_weight is not None and box.weight > inst.max_weight:
            with pytest.raises(InvalidInput, match="over the payload"):
                policy.choose(state, box)
            assert_unchanged(state, before)
            event("box heavier than the payload")
            continue
        if not extents:
            with pytest.raises(InvalidInput, match="does not fit container"):
                policy.choose(state, box)
            assert_unchanged(state, before)
            event("box fits no empty container")
            continue
        oracle.weight = box.weight
        choice = policy.choose(state, box)
        assert_unchanged(state, before)
        feasible_open = oracle.candidates(extents, range(oracle.n_open))
        if choice is None:
            assert not feasible_open, f"None although {feasible_open[0]} is feasible"
            assert oracle.n_open == inst.max_containers, "None although another container may open"
            event("no feasible position")
            continue
        if choice.container == oracle.n_open:
            assert not feasible_open, f"opened container {choice.container} although {feasible_open[0]} is feasible"
            event(f"opened container {choice.container}")
        found, key = expected_choice(policy, oracle, extents)
        best = min(found, key=key)
        assert as_row(choice) == best.where, f"{policy.name} chose {choice}, rule says {best}"
        if isinstance(policy, WallE | FeatureScore):
            assert choice.score == best.score
            check_rank(policy, state, box, found, key)
        state.place(choice, box)
        oracle.apply(*as_row(choice), box.weight, box.max_load)
        oracle.weight = 0.0
        rows.append(as_row(choice))
        placed_boxes.append(given_box(box))
        assert {tuple(int(v) for v in p) for p in search_points(state)} == oracle.points
    grids = replay(
        inst.container, rows, support=support, max_containers=inst.max_containers, boxes=placed_boxes,
        max_weight=inst.max_weight,
    )
    assert state.n_open == oracle.n_open == len(grids)
    for c, grid in enumerate(grids):
        voxel_columns = np.where(grid.any(axis=2), grid.shape[2] - np.argmax(grid[:, :, ::-1], axis=2), 0)
        assert np.array_equal(oracle.cols[c], voxel_columns)
        assert np.array_equal(state.heights[c], oracle.cols[c])
        assert state.packed_volume[c] == int(grid.sum())
    assert [as_row(p) for p in state.placements] == rows


@pytest.mark.parametrize("support", SUPPORTS)
@pytest.mark.parametrize("policy_name", list(POLICIES))
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(inst=instances())
def test_policy_decisions_follow_the_rules(policy_name: str, support: str, inst: Instance) -> None:
    run_shipment(POLICIES[policy_name](), inst, support)


@pytest.mark.parametrize("support", SUPPORTS)
@pytest.mark.parametrize("policy_name", list(POLICIES))
@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(inst=weighted_instances())
def test_weighted_decisions_follow_the_rules(policy_name: str, support: str, inst: Instance) -> None:
    run_shipment(POLICIES[policy_name](), inst, support)


def test_default_alphas_are_the_seeds() -> None:
    assert DEFAULT_ALPHAS == (0.75, 1.0, 1.0, 0.01, 1.0)
    assert WallESeed().alphas == DEFAULT_ALPHAS and WallESeed().name == "walle_seed"
    assert WallE().alphas == FREE_ALPHAS and WallE().name == "walle"
