"""feature_score's repeated-flow offsets (scored.REPEATED_OFFSETS): the kernel weighs the weights plus
repetition ** REPEATED_POWER times the offsets for a box small beside the container (REPEATED_SMALL), so
a flow of new boxes, and a box of which a few fill the container, are ranked exactly as without them and
a flow of a few small SKUs as by a policy whose weights were moved that far."""

from __future__ import annotations

import math

import pytest

from service.engine import Box, ContainerSpec, ShipmentState, Support, kernels
from service.policies import FeatureScore
from service.policies.scored import DEFAULT_WEIGHTS, REPEATED_OFFSETS, REPEATED_POWER, REPEATED_SMALL, RERANK_TERMS
from training.datasets import br_like_episodes


def _fill(policy: FeatureScore, state: ShipmentState, boxes: list[Box]) -> None:
    for box in boxes:
        p = policy.choose(state, box)
        assert p is not None
        state.place(p, box)


def _moved(repetition: float) -> FeatureScore:
    """The weights moved by hand as far as the offsets move them at this repetition, and no offsets."""
    weights = {name: DEFAULT_WEIGHTS.get(name, 0.0) + repetition**REPEATED_POWER * REPEATED_OFFSETS.get(name, 0.0)
               for name in kernels.FEATURES}
    weights |= {name: DEFAULT_WEIGHTS[name] for name in RERANK_TERMS}
    return FeatureScore(weights=weights, repeated={})


def test_the_offsets_weigh_the_cube_of_the_repetition() -> None:
    state = ShipmentState(ContainerSpec(60, 40, 30), 1)
    _fill(FeatureScore(), state, [Box(13, 11, 7)] * 6 + [Box(9, 8, 6)] * 4)
    r = state.repetition
    assert r == pytest.approx(1 - 2 / 10)
    box = Box(9, 8, 6)
    ranked = FeatureScore().rank(state, box, 10)
    by_hand = _moved(r).rank(state, box, 10)
    assert [(p.x, p.y, p.z, p.dx, p.dy, p.dz) for p in ranked] == [(p.x, p.y, p.z, p.dx, p.dy, p.dz) for p in by_hand]
    for mine, theirs in zip(ranked, by_hand, strict=True):
        assert mine.score == pytest.approx(theirs.score, abs=1e-9)
    # and not the plain weights: the offsets moved every score by a known amount
    plain = FeatureScore(repeated={}).rank(state, box, 10)
    assert any(not math.isclose(a.score, b.score, abs_tol=1e-9) for a, b in zip(ranked, plain, strict=False))


def test_a_box_that_a_few_copies_fill_the_container_with_ranks_as_without_the_offsets() -> None:
    state = ShipmentState(ContainerSpec(60, 40, 30), 1)
    _fill(FeatureScore(), state, [Box(13, 11, 7)] * 6 + [Box(9, 8, 6)] * 4)
    big = Box(20, 15, 8)  # 2400 cells: the container holds 30 of them, the gate's edge
    assert ContainerSpec(60, 40, 30).volume == REPEATED_SMALL * big.volume
    assert FeatureScore().rank(state, big, 5) != FeatureScore(repeated={}).rank(state, big, 5)
    bigger = Box(20, 15, 9)
    assert ContainerSpec(60, 40, 30).volume < REPEATED_SMALL * bigger.volume
    # (without the capacity re-ordering, which fills the container with the small kinds, under the offsets)
    plain = FeatureScore(repeated={}, capacity=0)
    assert FeatureScore(capacity=0).rank(state, bigger, 5) == plain.rank(state, bigger, 5)


def test_a_flow_of_new_boxes_ranks_as_without_the_offsets() -> None:
    state = ShipmentState(ContainerSpec(50, 40, 30), 2)
    boxes = [Box(5 + i, 4 + (i * 3) % 9, 3 + (i * 5) % 7) for i in range(12)]  # all distinct kinds
    _fill(FeatureScore(), state, boxes)
    assert state.repetition == 0.0
    box = Box(17, 4, 9)
    assert FeatureScore().rank(state, box, 5) == FeatureScore(repeated={}).rank(state, box, 5)


def test_a_few_sku_flow_packs_differently() -> None:
    """The offsets are not inert where the boxes repeat: over a generated 3-type BR-like truck, some decision
    differs from the plain weights' (which way it packs better: stop 29 in docs/history.md, tuning seeds)."""
    episode = next(iter(br_like_episodes(1, seed=1000, n_types=3)))
    placed = {}
    for name, policy in (("offsets", FeatureScore()), ("plain", FeatureScore(repeated={}))):
        state = ShipmentState(episode.container, episode.max_containers, Support.CORNERS)
        for box in episode.boxes:
            p = policy.choose(state, box)
            if p is not None:
                state.place(p, box)
        assert state.repetition > 0.9
        placed[name] = [(p.container, p.x, p.y, p.z, p.dx, p.dy, p.dz) for p in state.placements]
    assert placed["offsets"] != placed["plain"]


def test_the_offsets_are_checked() -> None:
    with pytest.raises(ValueError, match="unknown repeated-flow features"):
        FeatureScore(repeated={"dead_top": 1.0})
    with pytest.raises(ValueError, match="finite"):
        FeatureScore(repeated={"g_var": float("nan")})
