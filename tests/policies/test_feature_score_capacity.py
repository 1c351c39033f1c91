"""feature_score's capacity re-ordering (scored.FeatureScore.capacity): where a flow repeats itself and a
box is large beside its container, the best candidates in the first container holding the box are ordered
by the volume the container then still takes. Checked against a fill worked out here on a container
rebuilt by hand, and on ShipmentState.alone's copy of a container."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from service.engine import Box, ContainerSpec, InvalidInput, Placement, ShipmentState
from service.policies import FeatureScore
from service.policies.scored import CAPACITY_FLOW, REPEATED_SMALL
from tests.checker import GivenBox, Placed, replay
from training.datasets import cut_episodes, imm_like_episodes


def _packed(policy: FeatureScore, episode_boxes: list[Box], container: ContainerSpec, n: int) -> ShipmentState:
    state = ShipmentState(container, 64)
    for box in episode_boxes[:n]:
        p = policy.choose(state, box)
        if p is not None:
            state.place(p, box)
    return state


def _by_hand(state: ShipmentState, c: int, p: Placement, box: Box, kinds: list[Box]) -> float:
    """Container c rebuilt from the state's placements, `box` placed at p, then filled kind by kind, each
    box's volume weighed by its kind's count over the most frequent kind's."""
    most = max(state.box_counts.values())
    one = ShipmentState(state.spec_of(c) if c < state.n_open else state.container, 1, state.support)
    for q, b in zip(state.placements, state.boxes, strict=True):
        if q.container == c:
            one.place(Placement(0, q.x, q.y, q.z, q.dx, q.dy, q.dz, q.orientation), b)
    one.place(Placement(0, p.x, p.y, p.z, p.dx, p.dy, p.dz, p.orientation), box)
    plain = FeatureScore(capacity=0)
    taken = 0.0
    while True:
        for kind in kinds:
            q = plain.choose(one, kind)
            if q is not None:
                one.place(q, kind)
                taken += q.volume * state.box_counts.get(kind, 1) / most
                break
        else:
            return taken


def _gated_decisions(limit: int) -> list[tuple[ShipmentState, Box]]:
    """States of thpack9-like flows (tuning seed) just before a box that passes the capacity gate."""
    found = []
    for episode in imm_like_episodes(6, seed=1000):
        policy = FeatureScore()
        state = ShipmentState(episode.container, episode.max_containers, "corners")
        for box in episode.boxes:
            if state.repetition >= CAPACITY_FLOW and episode.container.volume < REPEATED_SMALL * box.volume:
                found.append((state.copy(), box))
                if len(found) % 3 == 0:
                    break  # a few decisions per flow
            p = policy.choose(state, box)
            if p is not None:
                state.place(p, box)
        if len(found) >= limit:
            break
    return found


def test_the_first_containers_candidates_go_by_what_it_still_takes() -> None:
    reordered = 0
    for state, box in _gated_decisions(9):
        policy, plain = FeatureScore(), FeatureScore(capacity=0)
        ranked = policy.rank(state, box, policy.capacity)
        before = plain.rank(state, box, policy.capacity)
        assert sorted(map(repr, ranked)) == sorted(map(repr, before))  # the same candidates, re-ordered
        c = before[0].container
        first = [p for p in before if p.container == c]
        assert [p.container for p in ranked[: len(first)]] == [c] * len(first)
        kinds = sorted(state.box_counts, key=lambda kind: -state.box_counts[kind])
        if box not in state.box_counts:
            kinds.append(box)
        takes = {repr(p): _by_hand(state, c, p, box, kinds) for p in first}
        values = [takes[repr(p)] for p in ranked[: len(first)]]
        assert values == pytest.approx(sorted(values, reverse=True))
        for a, b in itertools.pairwise(ranked[: len(first)]):
            if takes[repr(a)] == takes[repr(b)]:  # ties keep the weighted ranking's order
                assert before.index(a) < before.index(b)
        assert policy.choose(state, box) == ranked[0]
        reordered += ranked != before
    assert reordered >= 1  # the gate opened and the order moved somewhere


def test_new_flows_and_small_boxes_rank_as_without_it() -> None:
    episode = next(cut_episodes(1, seed=1000))  # cut pieces: every box new, repetition near 0
    state = _packed(FeatureScore(capacity=0), list(episode.boxes), episode.container, 60)
    assert state.repetition < CAPACITY_FLOW
    for box in episode.boxes[60:66]:
        assert FeatureScore().rank(state, box, 5) == FeatureScore(capacity=0).rank(state, box, 5)
    # a repeated flow of small boxes: a 60 x 40 x 30 container holds hundreds of these
    small = [Box(6, 5, 4)] * 30 + [Box(7, 4, 3)] * 30
    state = _packed(FeatureScore(capacity=0), small, ContainerSpec(60, 40, 30), 60)
    assert state.repetition > CAPACITY_FLOW
    assert FeatureScore().rank(state, Box(6, 5, 4), 5) == FeatureScore(capacity=0).rank(state, Box(6, 5, 4), 5)


@pytest.mark.parametrize("seed", [1, 2])
def test_big_boxes_are_laid_so_that_another_fits_and_the_load_replays(seed: int) -> None:
    # two 20 x 25 x 35 boxes fit a 35 x 35 x 40 container only lying (35 x 25 x 20, one on the other); standing
    # (35 up), the first leaves 5 cm above it and 10 cm beside it. Without capacity about one a container.
    rng = np.random.default_rng(seed)
    boxes = [Box(20, 25, 35)] * 30 + [Box(10, 15, 10)] * 20 + [Box(15, 20, 25)] * 20
    boxes = [boxes[i] for i in rng.permutation(len(boxes))]
    spec = ContainerSpec(35, 35, 40)
    used = {}
    for capacity in (0, 8):
        policy = FeatureScore(capacity=capacity)
        state = ShipmentState(spec, 64)
        for box in boxes:
            p = policy.choose(state, box)
            assert p is not None
            state.place(p, box)
        used[capacity] = state.n_open
    assert used[0] >= 28 and used[8] <= used[0] - 6  # seeds 1 and 2: 29 -> 21, 30 -> 20
    replay(
        (spec.length, spec.width, spec.height),
        [Placed(p.container, p.x, p.y, p.z, p.dx, p.dy, p.dz) for p in state.placements],
        "corners",
        64,
        [GivenBox(b.length, b.width, b.height) for b in boxes],
    )


def test_alone_is_one_container_of_the_state() -> None:
    container = ContainerSpec(30, 20, 20)
    state = ShipmentState(container, 4)
    boxes = [Box(10, 10, 10), Box(20, 10, 5), Box(10, 10, 10), Box(30, 20, 20), Box(5, 5, 5)]
    for box in boxes:
        p = FeatureScore(capacity=0).choose(state, box)
        assert p is not None
        state.place(p, box)
    for c in range(state.n_open):
        one = state.alone(c)
        assert one.n_open == 1 and one.max_containers == 1 and one.support == state.support
        assert np.array_equal(one.heights[0], state.heights[c])
        assert one.packed_volume[0] == state.packed_volume[c]
        assert len(one.placements) == sum(p.container == c for p in state.placements)
    empty = state.alone(state.n_open, Box(5, 5, 5))
    assert empty.n_open == 0 and empty.container == container
    with pytest.raises(ValueError, match="neither open nor the next"):
        state.alone(state.n_open + 1)
    typed = ShipmentState(ContainerSpec(10, 10, 10), 2, types=[ContainerSpec(10, 10, 10), ContainerSpec(40, 10, 10)])
    with pytest.raises(InvalidInput):
        typed.alone(0, Box(50, 50, 50))
    assert typed.alone(0, Box(30, 5, 5)).container == ContainerSpec(40, 10, 10)
