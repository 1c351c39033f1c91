"""WallE: the seed's stability-score heuristic, and the top-K candidate ranking PackMan uses.

S = -a1*G_var + a2*G_high + a3*G_flush - a4*(i+j) - a5*h, with a = (0.75, 1, 1, 0.01, 1) by default.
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

from service.engine import Box, Placement, ShipmentState, kernels

from .base import placement_from

DEFAULT_ALPHAS = (0.75, 1.0, 1.0, 0.01, 1.0)


@dataclass
class WallE:
    alphas: tuple[float, float, float, float, float] = DEFAULT_ALPHAS
    """(a1, a2, a3, a4, a5) of the stability score."""
    containers: Literal["in_order", "lined_up"] = "in_order"
    """How candidates in different containers compare: "in_order" (default) fills containers in
    order, any candidate in an earlier container outranking all in later ones; "lined_up" compares
    S alone across the lined-up containers (the literal reading of the seed)."""
    search: Literal["points", "cells"] = "points"
    """"points": the seed's search space; "cells": every anchor of every open container."""
    name: str = field(default="walle", init=False)

    def __post_init__(self) -> None:
        if len(self.alphas) != 5:
            raise ValueError("alphas needs five weights (a1..a5)")
        if self.search not in ("points", "cells"):
            raise ValueError(f"search must be 'points' or 'cells', got {self.search!r}")
        if self.containers not in ("in_order", "lined_up"):
            raise ValueError(f"containers must be 'in_order' or 'lined_up', got {self.containers!r}")
        self._alphas = np.asarray(self.alphas, dtype=np.float64)
        self._in_order = self.containers == "in_order"

    def choose(self, state: ShipmentState, box: Box) -> Placement | None:
        ranked = self.rank(state, box, 1)
        return ranked[0] if ranked else None

    def rank(self, state: ShipmentState, box: Box, k: int) -> list[Placement]:
        """The k best feasible placements by S, best first (fewer when fewer exist)."""
        if k < 1:
            raise ValueError("k must be >= 1")
        ext, orient_idx = state.fitting_extents(box)
        out_s = np.empty(k, dtype=np.float64)
        out_i = np.empty((k, 5), dtype=np.int64)
        height, support = state.container.height, int(state.support)
        n = 0
        if state.n_open and not state.known_unfit(ext):
            if self.search == "points":
                n = kernels.rank_points(
                    state.heights,
                    height,
                    state.points,
                    state.n_points,
                    ext,
                    support,
                    self._alphas,
                    self._in_order,
                    k,
                    out_s,
                    out_i,
                )
            if n == 0:
                n = kernels.rank_cells(
                    state.heights, 0, state.n_open, height, ext, support, self._alphas, self._in_order, k, out_s, out_i
                )
            if n == 0:
                state.note_unfit(ext)
        if n == 0 and state.can_open:
            c = state.n_open
            if self.search == "points":
                start = np.array([[c, 0, 0]], dtype=np.int32)
                n = kernels.rank_points(
                    state.heights, height, start, 1, ext, support, self._alphas, self._in_order, k, out_s, out_i
                )
            else:
                n = kernels.rank_cells(
                    state.heights, c, c + 1, height, ext, support, self._alphas, self._in_order, k, out_s, out_i
                )
        return [placement_from(box, orient_idx, out_i[t], float(out_s[t])) for t in range(n)]
