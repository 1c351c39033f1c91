"""feature_score's re-ranking terms (scored.RERANK_TERMS): the scores it returns are the kernel's less
the dead gaps (worked out with the brute-force oracle's longest_row), the order is the kernel's key on
those scores, and a flow that never repeats a box is ranked exactly as without the terms."""

from __future__ import annotations

import numpy as np
import pytest

from service.engine import Box, ContainerSpec, Placement, ShipmentState, kernels
from service.policies import FeatureScore
from service.policies.base import rank_candidates
from service.policies.scored import DEFAULT_WEIGHTS, RERANK_TERMS
from tests.engine import brute_force as bf
from training.datasets import cut_episodes


def _kernel_only() -> FeatureScore:
    return FeatureScore(weights={k: v for k, v in DEFAULT_WEIGHTS.items() if k not in RERANK_TERMS})


def _fill(policy: FeatureScore, state: ShipmentState, boxes: list[Box]) -> None:
    for box in boxes:
        p = policy.choose(state, box)
        assert p is not None
        state.place(p, box)


def test_scores_are_the_kernels_less_the_dead_gaps() -> None:
    container = ContainerSpec(60, 40, 30)
    state = ShipmentState(container, 1)
    boxes = [Box(13, 11, 7)] * 5 + [Box(9, 8, 6)] * 3
    _fill(FeatureScore(), state, boxes)
    box = Box(13, 11, 7)
    assert state.repetition == pytest.approx(1 - 2 / 8)
    policy = FeatureScore()
    kernel = _kernel_only().rank(state, box, policy.rerank)
    ranked = policy.rank(state, box, policy.rerank)
    assert {(p.x, p.y, p.z, p.dx, p.dy, p.dz) for p in ranked} == {(p.x, p.y, p.z, p.dx, p.dy, p.dz) for p in kernel}
    sides = {13, 11, 7, 9, 8, 6}
    r = state.repetition
    by_spot = {(p.x, p.y, p.z, p.dx, p.dy, p.dz): p.score for p in kernel}
    for p in ranked:
        top, gx, gy = 30 - p.z - p.dz, 60 - p.x - p.dx, 40 - p.y - p.dy
        dead_top = (top - bf.longest_row(sides, top)) / 30
        dead_side = (gx - bf.longest_row(sides, gx)) / 60 + (gy - bf.longest_row(sides, gy)) / 40
        expected = by_spot[(p.x, p.y, p.z, p.dx, p.dy, p.dz)] - r * (
            DEFAULT_WEIGHTS["dead_top"] * dead_top + DEFAULT_WEIGHTS["dead_side"] * dead_side)
        assert p.score == pytest.approx(expected, abs=1e-9)
    assert [p.score for p in ranked] == sorted((p.score for p in ranked), reverse=True)  # one container
    assert policy.choose(state, box) == ranked[0]
    assert policy.rank(state, box, 3) == ranked[:3]


def test_earlier_containers_still_come_first() -> None:
    container = ContainerSpec(20, 20, 20)
    state = ShipmentState(container, 3)
    state.place(Placement(0, 0, 0, 0, 20, 20, 14), Box(20, 20, 14))
    state.place(Placement(1, 0, 0, 0, 20, 20, 14), Box(20, 20, 14))
    ranked = FeatureScore().rank(state, Box(6, 6, 6), 10)
    containers = [p.container for p in ranked]
    assert containers == sorted(containers) and containers[0] == 0


def test_a_flow_of_new_boxes_ranks_as_without_the_terms() -> None:
    container = ContainerSpec(50, 40, 30)
    state = ShipmentState(container, 2)
    boxes = [Box(5 + i, 4 + (i * 3) % 9, 3 + (i * 5) % 7) for i in range(12)]  # all distinct kinds
    assert len({tuple(sorted(b.sides)) for b in boxes}) == len(boxes)
    _fill(FeatureScore(), state, boxes)
    assert state.repetition == 0.0
    box = Box(17, 4, 9)
    assert FeatureScore().rank(state, box, 5) == _kernel_only().rank(state, box, 5)


def test_weights_are_checked() -> None:
    with pytest.raises(ValueError, match="unknown features"):
        FeatureScore(weights={"dead_bottom": 1.0})
    with pytest.raises(ValueError, match="rerank"):
        FeatureScore(rerank=0)


def test_the_kernel_stops_early_only_where_the_first_candidates_cannot_change() -> None:
    # rank_candidates(enough=e) may stop at a container boundary once e are held: its first e (and
    # feature_score's choice) equal those of the full top-10, decision by decision, on a shipment
    # that fills several containers
    episode = next(iter(cut_episodes(1, seed=1001)))
    state = ShipmentState(episode.container, episode.max_containers, "corners")
    policy = FeatureScore()
    weights = np.asarray(policy.score_weights, dtype=np.float64)
    stopped_short = 0
    for box in episode.boxes[:150]:
        full = rank_candidates(state, box, 10, scorer=kernels.SCORE_FEATURES, weights=weights)
        for enough in (1, 3):
            early = rank_candidates(state, box, 10, scorer=kernels.SCORE_FEATURES, weights=weights, enough=enough)
            assert early[:enough] == full[:enough]
            stopped_short += len(early) < len(full)
        p = policy.choose(state, box)
        assert p is not None
        state.place(p, box)
    assert state.n_open >= 3 and stopped_short > 0
