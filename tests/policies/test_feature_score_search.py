"""feature_score's search space: every cell where it is cheap, and for a flow of new boxes up to
cells_new; the planners' view (planning()) keeps the seed's points beyond cells_below."""

from __future__ import annotations

import numpy as np
import pytest

from service.engine import Box, ContainerSpec, ShipmentState, kernels
from service.policies import FeatureScore
from service.policies.base import rank_candidates
from service.policies.models import DEFAULT_MODELS_DIR, ModelRegistry
from service.policies.packman import PackMan
from service.policies.scored import NEW_FLOW
from training.datasets import parcel_episodes

PALLET = ContainerSpec(120, 80, 150)  # 9600 cells: 57600 anchors with 6 orientations
TRUCK = ContainerSpec(587, 233, 220)


def test_the_search_space_by_size_and_flow() -> None:
    fs = FeatureScore()
    assert fs.search_for(ContainerSpec(10, 10, 10), 6, 1.0) == "cells"  # 600 <= cells_below, whatever the flow
    assert fs.search_for(PALLET, 6, 0.0) == "cells"  # new boxes, 57600 <= cells_new
    assert fs.search_for(PALLET, 6, NEW_FLOW) == "points"  # a flow that repeats itself
    assert fs.search_for(TRUCK, 6, 0.0) == "points"  # 820 k anchors
    planning = fs.planning()
    assert planning.cells_new == 0 and planning.weights == fs.weights and planning.rerank == fs.rerank
    assert planning.search_for(PALLET, 6, 0.0) == "points"
    assert planning.search_for(ContainerSpec(10, 10, 10), 6, 0.0) == "cells"
    assert planning.planning() is planning


def test_a_new_flow_on_a_pallet_is_ranked_over_every_cell() -> None:
    """Recomputed with the kernel ranking over each search space: the choice is the every-cell one, and
    on these parcels it differs from the points' somewhere (so the rule is what decided)."""
    fs = FeatureScore()
    ep = next(parcel_episodes(1, seed=3))
    state = ShipmentState(ep.container, ep.max_containers)
    differs = 0
    for box in ep.boxes[:60]:
        assert state.repetition < NEW_FLOW
        weights = np.asarray(fs.score_weights, dtype=np.float64)
        cells = rank_candidates(state, box, 1, scorer=kernels.SCORE_FEATURES, weights=weights, search="cells")
        points = rank_candidates(state, box, 1, scorer=kernels.SCORE_FEATURES, weights=weights, search="points")
        chosen = fs.choose(state, box)
        assert chosen == cells[0]
        assert fs.planning().choose(state, box) == points[0]
        differs += cells[0] != points[0]
        state.place(chosen, box)  # type: ignore[arg-type]
    assert differs > 0


def test_repeated_boxes_keep_the_points_beyond_cells_below() -> None:
    fs = FeatureScore()
    state = ShipmentState(PALLET, 4)
    box = Box(30, 20, 15)
    for _ in range(6):
        p = fs.choose(state, box)
        assert p is not None
        state.place(p, box)
    assert state.repetition >= NEW_FLOW
    assert fs.rank(state, box, 5) == FeatureScore(cells_new=0).rank(state, box, 5)


def test_packman_plans_over_its_candidate_policys_planning_view() -> None:
    registry = ModelRegistry.load(DEFAULT_MODELS_DIR)
    policy = PackMan(registry, registry.resolve(None))
    if policy.candidates != "feature_score":
        pytest.skip("the default model ranks another policy's candidates")
    view = policy.planning()
    assert view is not policy
    assert view._ranker.cells_new == 0 and policy._ranker.cells_new == FeatureScore().cells_new
    assert view.min_advantage == policy.min_advantage and view.k == policy.k
