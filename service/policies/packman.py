"""PackMan, served: a heuristic proposes the top-K placements, a trained Q-network picks one.

The network's input is features.py's (the same rows training computes); the network runs in an ONNX
Runtime session from the ModelRegistry. Nothing here imports torch.

Serving decisions made here: the K candidates come from the ranking policy the manifest names,
"candidates" (CANDIDATE_POLICIES): "walle_seed" (`WallESeed().rank`, the seed's WallE in its literal
units; the default, what the models trained before that field existed were trained on) or
"feature_score" (the default heuristic's ranking, `FeatureScore().rank`). With one candidate it is
returned without running the model; ties in Q go to the better rank (argmax takes the first), and
the argmax must beat the first candidate's Q by more than the manifest's "min_advantage" (0 when
absent, so older models choose exactly the argmax; features.pick), or for a box that keeps one side up
by more than "min_advantage_fixed_up" where the manifest has one (features.threshold_for: a model
trained mostly on boxes free to turn may be a worse judge of those; training/calibrate.py sets it).
K, the reduction and the feature set come from the manifest ("k", "reduction", "features": "v1" when
absent); the session's input is checked at construction (features.check_session_inputs), as the
registry already did at load.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from service.engine import Box, Placement, ShipmentState

from . import PACKMAN
from .features import (
    DEFAULT_K,
    INPUT_NAME,
    OUTPUT_NAME,
    ModelMismatch,
    Reduction,
    candidate_features,
    check_reduction,
    check_session_inputs,
    manifest_contract,
    manifest_thresholds,
    pick,
    threshold_for,
)
from .models import ModelRegistry
from .scored import FeatureScore
from .walle import WallESeed

Ranker = Any
"""A policy with rank(state, box, k) -> list[Placement], best first."""
CANDIDATE_POLICIES: dict[str, Callable[[], Ranker]] = {"walle_seed": WallESeed, "feature_score": FeatureScore}
"""The manifest's "candidates" values (features.CANDIDATES): which policy proposes a model's top-K."""


def candidate_policy(name: str) -> Ranker:
    """The ranking policy called `name` (CANDIDATE_POLICIES); ModelMismatch for an unknown one."""
    try:
        return CANDIDATE_POLICIES[name]()
    except KeyError:
        raise ModelMismatch(f"candidates must be one of {sorted(CANDIDATE_POLICIES)}, got {name!r}") from None


@dataclass
class PackMan:
    """The serving policy: the candidate policy's top-K, scored by the model's Q-network, best Q wins."""

    registry: ModelRegistry
    model_id: str
    name: str = field(default=PACKMAN, init=False)

    def __post_init__(self) -> None:
        self._session = self.registry.session(self.model_id)
        manifest = self.registry.manifest(self.model_id)
        self.reduction: Reduction = check_reduction(str(manifest.get("reduction", "max")))
        self.k = int(manifest.get("k", DEFAULT_K))
        if self.k < 1:
            raise ModelMismatch(f"manifest k must be >= 1, got {self.k}")
        self.feature_set, self.candidates = manifest_contract(manifest)
        self.min_advantage, self.min_advantage_fixed_up = manifest_thresholds(manifest)
        check_session_inputs(self._session, self.feature_set)
        self._ranker = candidate_policy(self.candidates)

    def planning(self) -> PackMan:
        """The same model over its candidate policy's planning ranking (FeatureScore.planning), for the
        planners; itself where that policy has none."""
        view = getattr(self._ranker, "planning", None)
        if view is None:
            return self
        other = copy.copy(self)
        other._ranker = view()
        return other

    def searches(self, state: ShipmentState, box: Box) -> str | None:
        """How its candidate policy searches for `box` (FeatureScore.searches); None where it does not say."""
        search = getattr(self._ranker, "searches", None)
        return None if search is None else str(search(state, box))

    @property
    def comparable_scores(self) -> bool:
        """Its placements carry the candidate policy's scores: comparable across boxes where that
        policy's are (feature_score's; not walle's, whose terms have units)."""
        return bool(getattr(self._ranker, "comparable_scores", False))

    def q_values(self, features: np.ndarray) -> np.ndarray:
        """Q per candidate row, float32 (n,)."""
        q: np.ndarray = self._session.run([OUTPUT_NAME], {INPUT_NAME: features})[0]
        return q.reshape(-1)

    def choose(self, state: ShipmentState, box: Box) -> Placement | None:
        ranked = self.rank(state, box, 1)
        return ranked[0] if ranked else None

    def rank(self, state: ShipmentState, box: Box, k: int) -> list[Placement]:
        """The k best placements as the model sees them: its choice first, then the rest of its K
        candidates by Q (ties to the better heuristic rank), then (k > K) the heuristic's next ones.
        What the planners roll out (look-ahead, orders); rank(…, 1) is choose."""
        candidates = self._ranker.rank(state, box, max(self.k, k))
        if len(candidates) <= 1:
            return candidates[:k]
        scored = candidates[: self.k]
        q = self.q_values(candidate_features(state, box, scored, self.reduction, self.k, self.feature_set))
        chosen = pick(q, threshold_for(box, self.min_advantage, self.min_advantage_fixed_up))
        rest = sorted((i for i in range(len(scored)) if i != chosen), key=lambda i: (-float(q[i]), i))
        return [scored[chosen], *(scored[i] for i in rest), *candidates[self.k :]][:k]
