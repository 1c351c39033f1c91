"""PackMan, served: WallE proposes the top-K placements, a trained Q-network picks one.

The network's input is features.py's (the same rows training computes); the network runs in an ONNX
Runtime session from the ModelRegistry. Nothing here imports torch.

Serving decisions made here: the K WallE candidates come from `WallESeed().rank(state, box, K)` (the
seed's WallE in its literal units, which the committed models were trained on; in_order containers,
points search); with one candidate it is returned without
running the model; ties in Q go to the better WallE rank (argmax takes the first). K and the
reduction come from the model's manifest ("k", "reduction"); the session's input is checked at
construction (features.check_session_inputs), as the registry already did at load.
"""

from __future__ import annotations

from dataclasses import dataclass, field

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
)
from .models import ModelRegistry
from .walle import WallESeed


@dataclass
class PackMan:
    """The serving policy: WallE's top-K, scored by the model's Q-network, best Q wins."""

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
        check_session_inputs(self._session)
        self._walle = WallESeed()

    def q_values(self, features: np.ndarray) -> np.ndarray:
        """Q per candidate row, float32 (n,)."""
        q: np.ndarray = self._session.run([OUTPUT_NAME], {INPUT_NAME: features})[0]
        return q.reshape(-1)

    def choose(self, state: ShipmentState, box: Box) -> Placement | None:
        candidates = self._walle.rank(state, box, self.k)
        if len(candidates) <= 1:
            return candidates[0] if candidates else None
        q = self.q_values(candidate_features(state, box, candidates, self.reduction, self.k))
        return candidates[int(np.argmax(q))]
