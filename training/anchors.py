"""Anchor-level views of a shipment for the learners that act on cells (training/learners/).

Every rule comes from the engine's kernels: feasibility and the resting level from `kernels.level_map`,
the score from `kernels.candidate_score` with WallE's scorer and weights (service.policies.walle). What
is here only loops those kernels over the anchors a learner asks about.

- `score_maps(state, c, box)`: WallE's stability score S of every anchor (x, y) of container c for
  every orientation of the box that fits the container: levels int32 (O, L, W) (-1: infeasible, and
  every anchor past L - dx or W - dy), scores float32 (O, L, W) (-inf where infeasible). The labels of
  the learned stability scores.
- `best_in_window(state, c, box, x0, x1, y0, y1)`: the feasible placement with the best S among the
  anchors x0 <= x <= x1, y0 <= y <= y1 (clipped to the container), every orientation; ties go to lower
  x, then y, then the earlier orientation. The seed's heuristic correction (a +-5 cell window around
  the agent's cell) and the hierarchical agent's "best score inside the sub-quadrant".
- `cells_scores(state, c, box, cells)`: z and S of a list of anchors (orientation, x, y): how a
  learned candidate generator's proposals are checked and scored exactly.
- `target_container(state, box)`: the container a learner places into: the first open container with
  a feasible anchor for some orientation, else a new one where allowed, else None. It is the rule
  WallE and feature_score follow ("in_order": containers fill in order, a new container only when no
  open one takes the box), so the learners choose where in a container, never which container.
- `pooled_view(hm, height, grid)`: a top view's adaptive max-pool to `grid` blocks (the block edges of
  service.policies.features), heights / H: the fixed-size state of the MLP agents.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from service.engine import Box, Placement, ShipmentState, kernels
from service.policies import WallE
from service.policies.base import placement_from
from service.policies.features import block_edges

N_FEATURES = kernels.N_FEATURES
REFERENCE = WallE()
"""The stability score the learners use and learn: the default WallE's (scale-free units, FREE_ALPHAS)."""


def walle_scorer(walle: WallE = REFERENCE) -> tuple[int, np.ndarray]:
    """(kernel scorer code, weights) of a WallE: what its ranking maximises."""
    scorer = kernels.SCORE_STABILITY if walle.units == "seed" else kernels.SCORE_FEATURES
    return scorer, np.asarray(walle.score_weights, dtype=np.float64)


@njit(cache=True, nogil=True)
def heightmap_score_maps(
    hm: np.ndarray,
    c: int,
    ext: np.ndarray,
    height: int,
    support: int,
    scorer: int,
    weights: np.ndarray,
    levels: np.ndarray,
    scores: np.ndarray,
) -> None:
    """Fill levels[o, x, y] (resting level) and scores[o, x, y] (the scorer's score, as container `c`) at every
    legal anchor of the heightmap `hm`, per orientation row of `ext`; illegal anchors keep what they held.
    score_maps is this for a state's container; the stability net's labels score every container as c = 0."""
    scratch = np.empty(N_FEATURES, dtype=np.float64)
    for o in range(ext.shape[0]):
        dx = ext[o, 0]
        dy = ext[o, 1]
        dz = ext[o, 2]
        lv = kernels.level_map(hm, dx, dy, dz, height, support)
        for x in range(lv.shape[0]):
            for y in range(lv.shape[1]):
                z = lv[x, y]
                if z < 0:
                    continue
                levels[o, x, y] = z
                scores[o, x, y] = kernels.candidate_score(hm, c, x, y, z, dx, dy, dz, height, scorer, weights, scratch)


@njit(cache=True, nogil=True)
def _best_in_window(
    hm: np.ndarray,
    c: int,
    ext: np.ndarray,
    height: int,
    support: int,
    scorer: int,
    weights: np.ndarray,
    x0: int,
    x1: int,
    y0: int,
    y1: int,
    out: np.ndarray,
) -> float:
    """Best S over anchors in [x0, x1] x [y0, y1], every orientation; out <- (x, y, z, o). -inf: none."""
    length, width = hm.shape
    scratch = np.empty(N_FEATURES, dtype=np.float64)
    best = -np.inf
    found = False
    for x in range(max(x0, 0), min(x1, length - 1) + 1):
        for y in range(max(y0, 0), min(y1, width - 1) + 1):
            for o in range(ext.shape[0]):
                dx = ext[o, 0]
                dy = ext[o, 1]
                dz = ext[o, 2]
                z = kernels.rest_level(hm, x, y, dx, dy, dz, height, support)
                if z < 0:
                    continue
                s = kernels.candidate_score(hm, c, x, y, z, dx, dy, dz, height, scorer, weights, scratch)
                if not found or s > best:  # strict: the scan order (x, y, o) breaks ties
                    found = True
                    best = s
                    out[0], out[1], out[2], out[3] = x, y, z, o
    return best


@njit(cache=True, nogil=True)
def _cells_scores(
    hm: np.ndarray,
    c: int,
    ext: np.ndarray,
    height: int,
    support: int,
    scorer: int,
    weights: np.ndarray,
    cells: np.ndarray,
    levels: np.ndarray,
    scores: np.ndarray,
) -> None:
    """levels[t], scores[t] <- z and S of anchor cells[t] = (o, x, y); -1 / -inf where infeasible."""
    scratch = np.empty(N_FEATURES, dtype=np.float64)
    for t in range(cells.shape[0]):
        o = cells[t, 0]
        x = cells[t, 1]
        y = cells[t, 2]
        dx = ext[o, 0]
        dy = ext[o, 1]
        dz = ext[o, 2]
        z = kernels.rest_level(hm, x, y, dx, dy, dz, height, support)
        levels[t] = z
        scores[t] = -np.inf
        if z >= 0:
            scores[t] = kernels.candidate_score(hm, c, x, y, z, dx, dy, dz, height, scorer, weights, scratch)


@njit(cache=True, nogil=True)
def _first_container(heights: np.ndarray, n_open: int, ext: np.ndarray, height: int, support: int) -> int:
    for c in range(n_open):
        for o in range(ext.shape[0]):
            lv = kernels.level_map(heights[c], ext[o, 0], ext[o, 1], ext[o, 2], height, support)
            if lv.size and lv.max() >= 0:
                return c
    return -1


@njit(cache=True, nogil=True)
def _pool_max(hm: np.ndarray, sx: np.ndarray, ex: np.ndarray, sy: np.ndarray, ey: np.ndarray, out: np.ndarray) -> None:
    for i in range(sx.shape[0]):
        for j in range(sy.shape[0]):
            m = 0
            for x in range(sx[i], ex[i]):
                for y in range(sy[j], ey[j]):
                    if hm[x, y] > m:
                        m = hm[x, y]
            out[i, j] = m


@dataclass(frozen=True)
class ScoreMaps:
    """WallE's S at every anchor of one container, per fitting orientation (see the module docstring)."""

    levels: np.ndarray
    """int32 (O, L, W): resting level z, -1 where infeasible."""
    scores: np.ndarray
    """float32 (O, L, W): S, -inf where infeasible."""
    ext: np.ndarray
    """int64 (O, 3): the fitting orientations' extents (dx, dy, dz)."""
    orient_idx: np.ndarray
    """Index of each fitting orientation in box.orientations."""

    @property
    def feasible(self) -> np.ndarray:
        return self.levels >= 0


def container_heights(state: ShipmentState, c: int) -> np.ndarray:
    """Container c's top view: an open one's, or zeros for the next one (c == n_open)."""
    if c < state.n_open:
        return state.heights[c]
    return np.zeros((state.container.length, state.container.width), dtype=np.int32)


def score_maps(state: ShipmentState, c: int, box: Box, walle: WallE = REFERENCE) -> ScoreMaps:
    """S of every anchor of container c for every fitting orientation of `box` (InvalidInput: fits none)."""
    ext, orient_idx = state.fitting_extents(box)
    spec = state.container
    levels = np.full((len(ext), spec.length, spec.width), -1, dtype=np.int32)
    scores = np.full((len(ext), spec.length, spec.width), -np.inf, dtype=np.float32)
    scorer, weights = walle_scorer(walle)
    heightmap_score_maps(
        container_heights(state, c), c, ext, spec.height, int(state.support), scorer, weights, levels, scores
    )
    return ScoreMaps(levels, scores, ext, orient_idx)


def best_in_window(
    state: ShipmentState, c: int, box: Box, x0: int, x1: int, y0: int, y1: int, walle: WallE = REFERENCE
) -> Placement | None:
    """The best-S feasible placement with its anchor in [x0, x1] x [y0, y1] of container c, or None."""
    ext, orient_idx = state.fitting_extents(box)
    scorer, weights = walle_scorer(walle)
    out = np.zeros(4, dtype=np.int64)
    s = _best_in_window(
        container_heights(state, c), c, ext, state.container.height, int(state.support), scorer, weights,
        x0, x1, y0, y1, out,
    )
    if not np.isfinite(s):
        return None
    x, y, z, o = (int(v) for v in out)
    return placement_from(box, orient_idx, np.array([c, x, y, z, o]), float(s))


def cells_scores(
    state: ShipmentState, c: int, box: Box, cells: np.ndarray, walle: WallE = REFERENCE
) -> tuple[np.ndarray, np.ndarray]:
    """(z, S) of the anchors cells[t] = (fitting orientation, x, y) of container c; -1 / -inf where infeasible."""
    ext, _ = state.fitting_extents(box)
    scorer, weights = walle_scorer(walle)
    cells = np.ascontiguousarray(cells, dtype=np.int64)
    levels = np.empty(len(cells), dtype=np.int64)
    scores = np.empty(len(cells), dtype=np.float64)
    _cells_scores(
        container_heights(state, c), c, ext, state.container.height, int(state.support), scorer, weights,
        cells, levels, scores,
    )
    return levels, scores


def target_container(state: ShipmentState, box: Box) -> int | None:
    """The first open container with a feasible anchor, else the next one if it may open, else None."""
    ext, _ = state.fitting_extents(box)
    c = _first_container(state.heights, state.n_open, ext, state.container.height, int(state.support))
    if c >= 0:
        return int(c)
    return state.n_open if state.can_open else None


def placement_at(state: ShipmentState, c: int, box: Box, o: int, x: int, y: int) -> Placement | None:
    """Fitting orientation o of `box` with its minimum corner at (x, y) of container c, resting where the
    engine says (kernels.rest_level), or None where that is infeasible."""
    ext, orient_idx = state.fitting_extents(box)
    dx, dy, dz = (int(v) for v in ext[o])
    z = kernels.rest_level(container_heights(state, c), x, y, dx, dy, dz, state.container.height, int(state.support))
    if z < 0:
        return None
    return placement_from(box, orient_idx, np.array([c, x, y, z, o]))


def pooled_view(hm: np.ndarray, height: int, grid: tuple[int, int]) -> np.ndarray:
    """float32 grid: the adaptive max over each block of the top view, / height."""
    sx, ex = block_edges(hm.shape[0], grid[0])
    sy, ey = block_edges(hm.shape[1], grid[1])
    out = np.zeros(grid, dtype=np.int32)
    _pool_max(hm, sx, ex, sy, ey, out)
    return out.astype(np.float32) / height
