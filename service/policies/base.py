"""The policy interface, and the scan helper the three baselines share."""

from __future__ import annotations

from typing import Protocol

import numpy as np

from service.engine import Box, ContainerSpec, Placement, ShipmentState, kernels
from service.engine.shipment import SEARCH_CELLS, SEARCH_POINTS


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
    c, x, y, z, o = row[:5].tolist()  # Python ints, at once (a planner builds thousands of these)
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
    enough: int | None = None,
    dead_gaps: tuple[np.ndarray, float, float] | None = None,
) -> list[Placement]:
    """The k best feasible placements by a kernel score (kernels.SCORE_*), best first.

    Feasible includes the weight rules (payload, load bearing: kernels.admissible), so every policy
    built on this ranking or on scan_choose keeps them. search "points": the seed's search space, then
    every cell of the open containers when it holds no feasible anchor, so "a new container only when
    no open one has a feasible position" holds exactly; "cells": every anchor. A new container is
    ranked only when no open one takes the box. enough: only the first `enough` are returned (k by
    default), and with in_order the scan may stop at a container boundary once that many are held
    (kernels.rank_points): enough for a caller that re-orders the top-k but keeps containers in order.
    dead_gaps (reach table, w_top, w_side): the top-k is re-scored and re-sorted by
    kernels.rescore_dead_gaps, each row at its own container's size, before the first `enough` are
    taken (feature_score).
    """
    if k < 1:
        raise ValueError("k must be >= 1")
    enough = k if enough is None else min(max(enough, 1), k)
    if not state.uniform:
        return _rank_mixed(state, box, k, scorer, weights, in_order, search, enough, dead_gaps)
    ext, orient_idx = state.fitting_extents(box)
    out_s = np.empty(k, dtype=np.float64)
    out_i = np.empty((k, 5), dtype=np.int64)
    height, support = state.container.height, int(state.support)
    limits = state.limits(box)
    n = 0
    if state.n_open and not state.known_unfit(ext, box.weight):
        if search == "points":
            skip, key = state.unfit_skip(ext, box.weight, SEARCH_POINTS)
            seen = np.zeros_like(skip)
            n = kernels.rank_points(
                state.heights, height, state.points, state.n_points, ext, support, scorer, weights, in_order, k,
                enough, out_s, out_i, limits, skip, seen,
            )
            state.note_seen(seen, key)
        if n == 0:
            skip, key = state.unfit_skip(ext, box.weight, SEARCH_CELLS)
            seen = np.zeros_like(skip)
            n = kernels.rank_cells(
                state.heights, 0, state.n_open, height, ext, support, scorer, weights, in_order, k, enough, out_s,
                out_i, limits, skip, seen,
            )
            state.note_seen(seen, key)
        if n == 0:
            state.note_unfit(ext, box.weight)
    if n == 0 and state.can_open:
        c = state.n_open
        skip = np.zeros(state.heights.shape[0], dtype=np.uint8)  # a new container: nothing known of it
        seen = np.zeros_like(skip)
        if search == "points":
            start = np.array([[c, 0, 0]], dtype=np.int32)
            n = kernels.rank_points(
                state.heights, height, start, 1, ext, support, scorer, weights, in_order, k, enough, out_s, out_i,
                limits, skip, seen,
            )
        else:
            n = kernels.rank_cells(
                state.heights, c, c + 1, height, ext, support, scorer, weights, in_order, k, enough, out_s, out_i,
                limits, skip, seen,
            )
    if dead_gaps is not None and n:
        spec = state.container
        dims = np.empty((n, 3), dtype=np.int64)
        dims[:] = (spec.length, spec.width, spec.height)
        kernels.rescore_dead_gaps(out_s, out_i, n, ext, dims, *dead_gaps, in_order)
    return [placement_from(box, orient_idx, out_i[t], float(out_s[t])) for t in range(min(n, enough))]


def scan_choose(state: ShipmentState, box: Box, mode: int) -> Placement | None:
    """Run the baselines' full scan over the open containers, then over a new one if allowed."""
    if not state.uniform:
        return _scan_mixed(state, box, mode)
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


# -- several container types: each container searched alone, at its own type's size -------------------
#
# The kernels take one heightmap size and one height; with several types each container is searched on
# a copy of its own heights (ShipmentState.stack_of, as container 0 of a one-container stack) and the
# results are merged by the same keys the kernels use across containers (kernels docstring). Scores
# differ from a one-type shipment's only in the "ij" term, which counts x + y within each container
# (i.e. WallE's "lined_up" compares containers by their own i + j).

Row = tuple[float, int, int, int, int, int]
"""(score, c, x, y, z, o) of one candidate."""


def _open_kinds(state: ShipmentState, box: Box) -> list[tuple[int, ContainerSpec]]:
    return [(c, state.spec_of(c)) for c in range(state.n_open)]


def _new_kind(state: ShipmentState, box: Box) -> tuple[int, ContainerSpec] | None:
    if not state.can_open:
        return None
    t = state.new_type(box)
    return None if t is None else (state.n_open, state.types[t])


def _container_points(state: ShipmentState, c: int) -> np.ndarray:
    pts = state.points[: state.n_points]
    own = np.ascontiguousarray(pts[pts[:, 0] == c])
    own[:, 0] = 0
    return own


def _rank_one(
    state: ShipmentState, box: Box, c: int, spec: ContainerSpec, ext: np.ndarray, k: int, scorer: int,
    weights: np.ndarray, in_order: bool, points: np.ndarray | None,
) -> list[Row]:
    out_s = np.empty(k, dtype=np.float64)
    out_i = np.empty((k, 5), dtype=np.int64)
    stack = state.stack_of(c, spec)
    limits = state.limits_of(box, c, spec)
    support = int(state.support)
    skip = np.zeros(stack.shape[0], dtype=np.uint8)  # one container searched alone: nothing to skip
    seen = np.zeros_like(skip)
    if points is not None:
        n = kernels.rank_points(
            stack, spec.height, points, len(points), ext, support, scorer, weights, in_order, k, k, out_s, out_i,
            limits, skip, seen,
        )
    else:
        n = kernels.rank_cells(
            stack, 0, 1, spec.height, ext, support, scorer, weights, in_order, k, k, out_s, out_i, limits, skip,
            seen,
        )
    rows: list[Row] = []
    for t in range(n):
        x, y, z, o = (int(v) for v in out_i[t, 1:5])
        rows.append((float(out_s[t]), c, x, y, z, o))
    return rows


def _rank_mixed(
    state: ShipmentState, box: Box, k: int, scorer: int, weights: np.ndarray, in_order: bool, search: str,
    enough: int, dead_gaps: tuple[np.ndarray, float, float] | None,
) -> list[Placement]:
    ext, orient_idx = state.fitting_extents(box)
    rows: list[Row] = []
    specs: dict[int, ContainerSpec] = {}
    if state.n_open and not state.known_unfit(ext, box.weight):
        open_kinds = _open_kinds(state, box)
        if search == "points":
            for c, spec in open_kinds:
                rows += _rank_one(state, box, c, spec, ext, k, scorer, weights, in_order, _container_points(state, c))
        if not rows:
            for c, spec in open_kinds:
                rows += _rank_one(state, box, c, spec, ext, k, scorer, weights, in_order, None)
        specs = dict(open_kinds)
        if not rows:
            state.note_unfit(ext, box.weight)
    if not rows:
        new = _new_kind(state, box)
        if new is not None:
            c, spec = new
            start = np.zeros((1, 3), dtype=np.int32) if search == "points" else None
            rows = _rank_one(state, box, c, spec, ext, k, scorer, weights, in_order, start)
            specs = {c: spec}
    if in_order:
        rows.sort(key=lambda r: (r[1], -r[0], r[2], r[3], r[5]))
    else:
        rows.sort(key=lambda r: (-r[0], r[1], r[2], r[3], r[5]))
    rows = rows[:k]
    if dead_gaps is not None and rows:
        out_s = np.array([r[0] for r in rows], dtype=np.float64)
        out_i = np.array([r[1:] for r in rows], dtype=np.int64)
        dims = np.array([(s.length, s.width, s.height) for s in (specs[r[1]] for r in rows)], dtype=np.int64)
        kernels.rescore_dead_gaps(out_s, out_i, len(rows), ext, dims, *dead_gaps, in_order)
        return [placement_from(box, orient_idx, out_i[t], float(out_s[t])) for t in range(min(len(rows), enough))]
    return [placement_from(box, orient_idx, np.array(r[1:]), r[0]) for r in rows[:enough]]


def _scan_mixed(state: ShipmentState, box: Box, mode: int) -> Placement | None:
    ext, orient_idx = state.fitting_extents(box)
    if state.n_open and not state.known_unfit(ext, box.weight):
        found = _scan_containers(state, box, ext, mode, _open_kinds(state, box))
        if found is not None:
            return placement_from(box, orient_idx, found)
        state.note_unfit(ext, box.weight)
    new = _new_kind(state, box)
    if new is None:
        return None
    found = _scan_containers(state, box, ext, mode, [new])
    return None if found is None else placement_from(box, orient_idx, found)


def _scan_containers(
    state: ShipmentState, box: Box, ext: np.ndarray, mode: int, containers: list[tuple[int, ContainerSpec]]
) -> np.ndarray | None:
    """kernels.scan's choice over `containers`, each scanned alone; its row (c, x, y, z, o) or None."""
    out = np.empty(5, dtype=np.int64)
    support = int(state.support)
    if mode == kernels.MODE_FIRST:  # orientation outermost, then container (kernels.scan)
        prepared: dict[int, tuple[np.ndarray, tuple]] = {}  # each container's copies, made once when first scanned
        for o in range(len(ext)):
            one = np.ascontiguousarray(ext[o : o + 1])
            for c, spec in containers:
                if c not in prepared:
                    prepared[c] = (state.stack_of(c, spec), state.limits_of(box, c, spec))
                stack, limits = prepared[c]
                if kernels.scan(stack, 0, 1, spec.height, one, support, mode, out, limits):
                    return np.array([c, out[1], out[2], out[3], o], dtype=np.int64)
        return None
    best: tuple[tuple[int, ...], np.ndarray] | None = None
    for c, spec in containers:
        limits = state.limits_of(box, c, spec)
        if not kernels.scan(state.stack_of(c, spec), 0, 1, spec.height, ext, support, mode, out, limits):
            continue
        row = np.array([c, out[1], out[2], out[3], out[4]], dtype=np.int64)
        if mode in (kernels.MODE_DBL, kernels.MODE_HM):
            return row  # the container comes first in their keys: the earliest container with a fit
        z, x, y, o = int(out[3]), int(out[1]), int(out[2]), int(out[4])
        key = (z if mode == kernels.MODE_LOWEST else -z, c, y, x, o)
        if best is None or key < best[0]:
            best = (key, row)
    return None if best is None else best[1]
