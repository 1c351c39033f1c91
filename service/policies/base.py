"""The policy interface, and the scan helper the three baselines share."""

from __future__ import annotations

from typing import Protocol

import numpy as np

from service.engine import Box, Placement, ShipmentState, kernels


class Policy(Protocol):
    """Chooses where a box goes. Never changes the state: the caller applies the placement."""

    name: str

    def choose(self, state: ShipmentState, box: Box) -> Placement | None:
        """A feasible placement for `box`, or None when it fits nowhere (and no container may open).

        Raises InvalidInput when the box cannot fit even an empty container.
        """
        ...


def placement_from(box: Box, orient_idx: np.ndarray, row: np.ndarray, score: float | None = None) -> Placement:
    """Build a Placement from a kernel result row (c, x, y, z, o), o indexing `orient_idx`."""
    c, x, y, z, o = (int(v) for v in row[:5])
    orientation = box.orientations[int(orient_idx[o])]
    return Placement(c, x, y, z, orientation.dx, orientation.dy, orientation.dz, orientation.name, score)


def rank_candidates(
    state: ShipmentState,
    box: Box,
    k: int,
    *,
    scorer: int,
    weights: np.ndarray,
    in_order: bool = True,
    search: str = "points",
) -> list[Placement]:
    """The k best feasible placements by a kernel score (kernels.SCORE_*), best first.

    Feasible includes the weight rules (payload, load bearing: kernels.admissible), so every policy
    built on this ranking or on scan_choose keeps them. search "points": the seed's search space, then
    every cell of the open containers when it holds no feasible anchor, so "a new container only when
    no open one has a feasible position" holds exactly; "cells": every anchor. A new container is
    ranked only when no open one takes the box.
    """
    if k < 1:
        raise ValueError("k must be >= 1")
    ext, orient_idx = state.fitting_extents(box)
    out_s = np.empty(k, dtype=np.float64)
    out_i = np.empty((k, 5), dtype=np.int64)
    height, support = state.container.height, int(state.support)
    limits = state.limits(box)
    n = 0
    if state.n_open and not state.known_unfit(ext, box.weight):
        if search == "points":
            n = kernels.rank_points(
                state.heights, height, state.points, state.n_points, ext, support, scorer, weights, in_order, k,
                out_s, out_i, limits,
            )
        if n == 0:
            n = kernels.rank_cells(
                state.heights, 0, state.n_open, height, ext, support, scorer, weights, in_order, k, out_s, out_i,
                limits,
            )
        if n == 0:
            state.note_unfit(ext, box.weight)
    if n == 0 and state.can_open:
        c = state.n_open
        if search == "points":
            start = np.array([[c, 0, 0]], dtype=np.int32)
            n = kernels.rank_points(
                state.heights, height, start, 1, ext, support, scorer, weights, in_order, k, out_s, out_i, limits
            )
        else:
            n = kernels.rank_cells(
                state.heights, c, c + 1, height, ext, support, scorer, weights, in_order, k, out_s, out_i, limits
            )
    return [placement_from(box, orient_idx, out_i[t], float(out_s[t])) for t in range(n)]


def scan_choose(state: ShipmentState, box: Box, mode: int) -> Placement | None:
    """Run the baselines' full scan over the open containers, then over a new one if allowed."""
    ext, orient_idx = state.fitting_extents(box)
    out = np.empty(5, dtype=np.int64)
    height, support = state.container.height, int(state.support)
    limits = state.limits(box)
    if state.n_open and not state.known_unfit(ext, box.weight):
        if kernels.scan(state.heights, 0, state.n_open, height, ext, support, mode, out, limits):
            return placement_from(box, orient_idx, out)
        state.note_unfit(ext, box.weight)
    c = state.n_open
    if state.can_open and kernels.scan(state.heights, c, c + 1, height, ext, support, mode, out, limits):
        return placement_from(box, orient_idx, out)
    return None
