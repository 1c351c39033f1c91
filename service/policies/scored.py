"""feature_score: the weighted sum of the scale-free placement terms kernels.FEATURES, best first.

Each term is a ratio of like quantities (ring cells, H, L, W, the box's own sides), so one weight
vector serves a 10 x 10 bin, an 80 x 45 container and a 587 x 233 truck alike. The weights
(DEFAULT_WEIGHTS) were chosen by training/tune_policy.py on tuning seeds and generated instances
only; its record is training/tuned/feature_score.json.

Where it is cheap (L x W x orientations <= cells_below, e.g. a 10 x 10 bin) every anchor is
searched, elsewhere the seed's corner points (with the every-cell fallback before a new container
opens, as for WallE). Containers fill in order: any candidate in an earlier container outranks every
candidate in a later one. Ties: lower x, then y, then the earlier orientation.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from service.engine import Box, ContainerSpec, Placement, ShipmentState, kernels

from .base import rank_candidates

DEFAULT_WEIGHTS: dict[str, float] = {
    "g_var": 0.2847,
    "g_high": -0.1382,
    "g_flush": 0.1858,
    "z": -0.395,
    "top": 0.3331,
    "x": -0.2431,
    "y": -0.2928,
    "void": -0.3166,
    "contact": 0.4899,
    "support": 0.3101,
    "dz": 0.1098,
    "upright": -0.0616,
    "across": -0.0368,
}
"""Weight per kernels.FEATURES name (missing names weigh 0), as training/tuned/feature_score.json
records them: low resting levels, side contact with walls and neighbours, a level bottom, little
trapped void, the near end and side of the container first (walls build along its length), boxes
lying rather than standing on end. (g_var weighs positive: with contact in the score, a box sunk into
a pit scores well.) The search started from the previous weights (those without the two orientation
terms); a second search from these found nothing better in 14 generations."""


@dataclass
class FeatureScore:
    weights: dict[str, float] = field(default_factory=lambda: dict(DEFAULT_WEIGHTS))
    """Weight per kernels.FEATURES name; missing names weigh 0."""
    cells_below: int = 2048
    """Search every cell when L x W x orientations is at most this (a 10 x 10 bin: 600 anchors), else
    the seed's points; 0: always the points."""
    in_order: bool = True
    """Containers fill in order (any candidate in an earlier one first); False: the score alone decides."""
    name: str = field(default="feature_score", init=False)

    def __post_init__(self) -> None:
        unknown = set(self.weights) - set(kernels.FEATURES)
        if unknown:
            raise ValueError(f"unknown features {sorted(unknown)}; known: {', '.join(kernels.FEATURES)}")
        if not all(np.isfinite(v) for v in self.weights.values()):
            raise ValueError("weights must be finite")
        self._weights = np.zeros(kernels.N_FEATURES, dtype=np.float64)
        for name, value in self.weights.items():
            self._weights[kernels.FEATURES.index(name)] = value

    @property
    def score_weights(self) -> tuple[float, ...]:
        """One weight per kernels.FEATURES entry, in order."""
        return tuple(float(w) for w in self._weights)

    def search_for(self, container: ContainerSpec, n_orientations: int) -> str:
        """"cells" where every anchor is cheap to score, else "points"."""
        return "cells" if container.cells * n_orientations <= self.cells_below else "points"

    def choose(self, state: ShipmentState, box: Box) -> Placement | None:
        ranked = self.rank(state, box, 1)
        return ranked[0] if ranked else None

    def rank(self, state: ShipmentState, box: Box, k: int) -> list[Placement]:
        """The k best feasible placements by the weighted features, best first."""
        ext, _ = state.fitting_extents(box)
        return rank_candidates(
            state, box, k, scorer=kernels.SCORE_FEATURES, weights=self._weights, in_order=self.in_order,
            search=self.search_for(state.container, len(ext)),
        )
