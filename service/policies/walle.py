"""WallE: the seed's stability-score heuristic, and the top-K candidate ranking PackMan uses.

S = -a1*G_var + a2*G_high + a3*G_flush - a4*(i+j) - a5*h.

Two unit systems ("units"):
- "free" (default): each term divided by its natural scale, so one set of weights means the same
  on a 10 x 10 bin, an 80 x 45 container and a 587 x 233 truck: G_var / (ring cells x H), G_high and
  G_flush / ring cells, (i + j) / (L + W), h / H (kernels.FEATURES). Weights FREE_ALPHAS, tuned on
  training seeds only (training/tune_policy.py).
- "seed": the seed's literal units (cells) and weights a = (0.75, 1, 1, 0.01, 1), the policy
  "walle_seed". PackMan's committed models were trained on its candidates and keep them.
Where the seed is silent, decided here (and tested in tests/engine/test_engine_scores.py):

- Neighbour ring: the cells sharing an edge with the footprint (four side strips, no diagonal
  corners), inside the container; walls contribute nothing.
- G_var = sum over the ring of |h_cell - (z + dz)|, against the box's top after placing;
  G_high counts ring cells above z + dz, G_flush ring cells exactly at z + dz.
- h is the resting level z of the box's bottom.
- i + j = (c * L + x) + y: the containers are lined up along x (the seed's 16 x 80 -> 1280 view).
- Across containers, by default ("in_order") a candidate in an earlier container outranks every
  candidate in a later one: containers are filled in order. The literal lined-up comparison of S
  ("lined_up") lets the h term pull every box to the floor of the newest container; on the cut set
  it used 16.0 containers at 60.6 % fill against 13.8 at 72.5 % for "in_order" (5 episodes).
- Search space ("points", the seed's): the corner points of placed boxes (kernels.update_points),
  each evaluated at the anchors (i + sx*b, j + sy*l), sx, sy in {-1, 0, 1}, for every orientation
  and open container. "cells" evaluates every anchor instead.
- When the search space holds no feasible anchor in any open container, every cell of the open
  containers is tried before a new container is opened, so the shipment rule ("a new container
  only when no open one has a feasible position") holds exactly for both search modes.
- Ties: the earlier container, lower x, lower y, earlier orientation (kernels module docstring).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from service.engine import Box, ContainerSpec, Placement, ShipmentState, kernels

from .base import rank_candidates

DEFAULT_ALPHAS = (0.75, 1.0, 1.0, 0.01, 1.0)
"""The seed's weights, in its literal units (units="seed")."""

FREE_ALPHAS = (0.9593, 0.0555, 0.1577, 0.2056, 0.0976)
"""Weights for the scale-free terms (units="free"), as training/tuned/walle.json records them: chosen by
`python -m training.tune_policy --policy walle` on tuning seeds only."""

FREE_TERMS = ("g_var", "g_high", "g_flush", "ij", "z")
"""The kernels.FEATURES terms of the scale-free S, in alpha order."""
_FREE_SIGNS = (-1.0, 1.0, 1.0, -1.0, -1.0)


def free_weights(alphas: tuple[float, ...]) -> np.ndarray:
    """The kernels.FEATURES weight vector of a scale-free S with weights a1..a5."""
    w = np.zeros(kernels.N_FEATURES, dtype=np.float64)
    for term, sign, a in zip(FREE_TERMS, _FREE_SIGNS, alphas, strict=True):
        w[kernels.FEATURES.index(term)] = sign * a
    return w


@dataclass
class WallE:
    alphas: tuple[float, float, float, float, float] | None = None
    """(a1, a2, a3, a4, a5) of the stability score; None: FREE_ALPHAS or DEFAULT_ALPHAS by units."""
    units: Literal["free", "seed"] = "free"
    """"free": every term over its natural scale (default); "seed": the seed's literal cells."""
    containers: Literal["in_order", "lined_up"] = "in_order"
    """How candidates in different containers compare: "in_order" (default) fills containers in
    order, any candidate in an earlier container outranking all in later ones; "lined_up" compares
    S alone across the lined-up containers (the literal reading of the seed)."""
    search: Literal["points", "cells"] = "points"
    """"points": the seed's search space; "cells": every anchor of every open container."""
    name: str = field(default="walle", init=False)

    def __post_init__(self) -> None:
        if self.units not in ("free", "seed"):
            raise ValueError(f"units must be 'free' or 'seed', got {self.units!r}")
        if self.alphas is None:
            self.alphas = FREE_ALPHAS if self.units == "free" else DEFAULT_ALPHAS
        if len(self.alphas) != 5:
            raise ValueError("alphas needs five weights (a1..a5)")
        if self.search not in ("points", "cells"):
            raise ValueError(f"search must be 'points' or 'cells', got {self.search!r}")
        if self.containers not in ("in_order", "lined_up"):
            raise ValueError(f"containers must be 'in_order' or 'lined_up', got {self.containers!r}")
        if self.units == "seed":
            self._scorer = kernels.SCORE_STABILITY
            self._weights = np.asarray(self.alphas, dtype=np.float64)
            self.name = "walle_seed"
        else:
            self._scorer = kernels.SCORE_FEATURES
            self._weights = free_weights(self.alphas)
        self._in_order = self.containers == "in_order"

    @property
    def score_weights(self) -> tuple[float, ...]:
        """The kernel's weights: the five alphas (units "seed") or one per kernels.FEATURES ("free")."""
        return tuple(float(w) for w in self._weights)

    def search_for(self, container: ContainerSpec, n_orientations: int) -> str:
        """The search space used for this container: `search`, whatever the size."""
        return self.search

    def choose(self, state: ShipmentState, box: Box) -> Placement | None:
        ranked = self.rank(state, box, 1)
        return ranked[0] if ranked else None

    def rank(self, state: ShipmentState, box: Box, k: int) -> list[Placement]:
        """The k best feasible placements by S, best first (fewer when fewer exist)."""
        return rank_candidates(
            state, box, k, scorer=self._scorer, weights=self._weights, in_order=self._in_order, search=self.search
        )


@dataclass
class WallESeed(WallE):
    """The seed's WallE: literal units and weights (the policy "walle_seed")."""

    units: Literal["free", "seed"] = "seed"
