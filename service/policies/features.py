"""PackMan's input, in one place: the state reduction, the feature rows, the ONNX model's contract.

Serving (service.policies.packman) and training (training/) both import this module; it imports
nothing but the engine (no torch, no ONNX Runtime).

State per candidate (one row of `candidate_features`, float32, F = N_FEATURES = 2 * 800 + N_EXTRAS):

- current view: the shipment's `max_containers` top views lined up along x (container c covers
  lined-up columns c*L .. c*L + L - 1; the seed's 16 x 80 x 45 -> 1280 x 45), heights / H, reduced
  to GRID = 5 x 160 (5 blocks across the width W, 160 along the lined-up length), flattened
  row-major (row = width block). Containers not opened yet are all zero.
- projected view: the same after placing the candidate (its footprint set to (z + dz) / H).
- extras (EXTRAS, in this order): dx/L, dy/W, dz/H (the oriented box), z/H (resting level),
  (z+dz)/H (its top), (c*L + x)/(C*L) (lined-up position), y/W, opens_new (1 when the candidate
  opens a new container), S/(H * 2(dx+dy)) (`stability_norm`: WallE's stability score over the
  worst-case ring variation, so it is scale-free; the step reward uses it too), rank/K (WallE's rank
  of the candidate), box volume / container volume, n_open / C. Every extra is a ratio, so one model
  serves any container size and count.

Reductions (`Reduction`), both selectable, both over adaptive blocks:

- Block edges: for n cells into m blocks, block i covers [floor(i*n/m), ceil((i+1)*n/m)) (the
  convention of torch's adaptive pooling): exact 8 x 9 blocks for the seed's 1280 x 45, and valid
  for any size, including n < m (cells then repeat across blocks).
- "max": the seed's max-pooling, max of heights / H over the block.
- "aggregate": the seed's (mean - min) / (max - min) over the block; a flat block (max == min,
  the 0/0 case) gives 0, the value a block whose cells are nearly all at its minimum tends to.

Speed: the current view is reduced once per decision (`reduce_view`); a candidate's projected view
copies it and recomputes only the blocks its footprint touches (`project_views`). For "max" this is
max(block, top/H), exact because a placement only raises the footprint (z is its maximum).

The model's contract: one float input INPUT_NAME of shape [K, N_FEATURES] (K dynamic: the K
candidates of one decision as one batch) and one output OUTPUT_NAME of shape [K], one Q per
candidate; `check_session_inputs` refuses a session that takes anything else. DEFAULT_K is the K of
a model whose manifest does not say.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache
from typing import Any, Literal

import numpy as np
from numba import njit

from service.engine import Box, ContainerSpec, Placement, ShipmentState

Reduction = Literal["max", "aggregate"]
REDUCTIONS: tuple[Reduction, ...] = ("max", "aggregate")
GRID = (5, 160)
"""(width blocks, lined-up length blocks) of the reduced top view."""
VIEW_SIZE = GRID[0] * GRID[1]
EXTRAS = (
    "dx_over_L",
    "dy_over_W",
    "dz_over_H",
    "z_over_H",
    "top_over_H",
    "lined_x",
    "y_over_W",
    "opens_new",
    "stability_norm",
    "rank_over_K",
    "box_volume_ratio",
    "open_ratio",
)
N_EXTRAS = len(EXTRAS)
N_FEATURES = 2 * VIEW_SIZE + N_EXTRAS
DEFAULT_K = 10
INPUT_NAME = "candidates"
OUTPUT_NAME = "q"

_MODE = {"max": 0, "aggregate": 1}


def check_reduction(reduction: str) -> Reduction:
    if reduction not in REDUCTIONS:
        raise ValueError(f"reduction must be one of {REDUCTIONS}, got {reduction!r}")
    return reduction


@lru_cache(maxsize=64)
def block_edges(n: int, m: int) -> tuple[np.ndarray, np.ndarray]:
    """Adaptive block edges: block i of m over n cells is [start[i], end[i]) (int64 arrays)."""
    i = np.arange(m, dtype=np.int64)
    start = (i * n) // m
    end = -((-(i + 1) * n) // m)  # ceil
    start.flags.writeable = False
    end.flags.writeable = False
    return start, end


@njit(cache=True, nogil=True)
def _block_value(
    heights: np.ndarray,
    length: int,
    inv_h: float,
    u0: int,
    u1: int,
    v0: int,
    v1: int,
    mode: int,
    fc: int,
    fx0: int,
    fx1: int,
    fy0: int,
    fy1: int,
    top: int,
) -> float:
    """One block's value; lined-up columns u0..u1-1, width rows v0..v1-1.

    Cells of container fc inside [fx0, fx1) x [fy0, fy1) read as `top` (the projected footprint);
    fc = -1 disables the override. Containers at or beyond heights.shape[0] read as 0.
    """
    cap = heights.shape[0]
    hmax = -1
    hmin = 1 << 30
    total = 0
    count = 0
    for u in range(u0, u1):
        c = u // length
        x = u - c * length
        in_x = c == fc and fx0 <= x < fx1
        for v in range(v0, v1):
            if in_x and fy0 <= v < fy1:
                h = top
            elif c < cap:
                h = heights[c, x, v]
            else:
                h = 0
            if h > hmax:
                hmax = h
            if h < hmin:
                hmin = h
            total += h
            count += 1
    if mode == 0:
        return hmax * inv_h
    if hmax == hmin:
        return 0.0
    return (total / count - hmin) / (hmax - hmin)


@njit(cache=True, nogil=True)
def _reduce(
    heights: np.ndarray,
    length: int,
    inv_h: float,
    us: np.ndarray,
    ue: np.ndarray,
    vs: np.ndarray,
    ve: np.ndarray,
    mode: int,
    out: np.ndarray,
) -> None:
    for r in range(vs.shape[0]):
        for q in range(us.shape[0]):
            out[r, q] = _block_value(heights, length, inv_h, us[q], ue[q], vs[r], ve[r], mode, -1, 0, 0, 0, 0, 0)


@njit(cache=True, nogil=True)
def _project(
    heights: np.ndarray,
    length: int,
    inv_h: float,
    us: np.ndarray,
    ue: np.ndarray,
    vs: np.ndarray,
    ve: np.ndarray,
    mode: int,
    current: np.ndarray,
    cands: np.ndarray,
    out: np.ndarray,
) -> None:
    """out[k] = current with the blocks touched by candidate k recomputed; cands rows (c, x, y, dx, dy, top)."""
    for k in range(cands.shape[0]):
        c, x, y, dx, dy, top = cands[k, 0], cands[k, 1], cands[k, 2], cands[k, 3], cands[k, 4], cands[k, 5]
        out[k] = current
        a0 = c * length + x
        a1 = a0 + dx
        for q in range(us.shape[0]):
            if ue[q] <= a0 or us[q] >= a1:
                continue
            for r in range(vs.shape[0]):
                if ve[r] <= y or vs[r] >= y + dy:
                    continue
                if mode == 0:
                    t = top * inv_h
                    if t > out[k, r, q]:
                        out[k, r, q] = t
                else:
                    out[k, r, q] = _block_value(
                        heights, length, inv_h, us[q], ue[q], vs[r], ve[r], mode, c, x, x + dx, y, y + dy, top
                    )


def _edges_for(state: ShipmentState) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    us, ue = block_edges(state.max_containers * state.container.length, GRID[1])
    vs, ve = block_edges(state.container.width, GRID[0])
    return us, ue, vs, ve


def reduce_view(state: ShipmentState, reduction: Reduction) -> np.ndarray:
    """The current lined-up top view reduced to GRID, float32 (5, 160)."""
    out = np.empty(GRID, dtype=np.float32)
    us, ue, vs, ve = _edges_for(state)
    _reduce(state.heights, state.container.length, 1.0 / state.container.height, us, ue, vs, ve, _MODE[reduction], out)
    return out


def project_views(
    state: ShipmentState, current: np.ndarray, candidates: Sequence[Placement], reduction: Reduction
) -> np.ndarray:
    """Projected reduced views, float32 (K, 5, 160), one per candidate placement."""
    cands = np.array([(p.container, p.x, p.y, p.dx, p.dy, p.z + p.dz) for p in candidates], dtype=np.int64).reshape(
        -1, 6
    )
    out = np.empty((len(candidates), *GRID), dtype=np.float32)
    us, ue, vs, ve = _edges_for(state)
    _project(
        state.heights,
        state.container.length,
        1.0 / state.container.height,
        us,
        ue,
        vs,
        ve,
        _MODE[reduction],
        current,
        cands,
        out,
    )
    return out


def stability_norm(p: Placement, height: int) -> float:
    """WallE's stability score S of `p` over H * 2 * (dx + dy), the worst-case ring variation (0 without S)."""
    score = p.score if p.score is not None else 0.0
    return score / (height * 2 * (p.dx + p.dy))


def extras(state: ShipmentState, box: Box, candidates: Sequence[Placement], k: int) -> np.ndarray:
    """The extra features (EXTRAS), float32 (n, N_EXTRAS)."""
    spec = state.container
    n_lined = state.max_containers * spec.length
    rows = []
    for rank, p in enumerate(candidates):
        rows.append(
            (
                p.dx / spec.length,
                p.dy / spec.width,
                p.dz / spec.height,
                p.z / spec.height,
                (p.z + p.dz) / spec.height,
                (p.container * spec.length + p.x) / n_lined,
                p.y / spec.width,
                float(p.container >= state.n_open),
                stability_norm(p, spec.height),
                rank / k,
                box.volume / spec.volume,
                state.n_open / state.max_containers,
            )
        )
    return np.array(rows, dtype=np.float32).reshape(-1, N_EXTRAS)


def candidate_features(
    state: ShipmentState, box: Box, candidates: Sequence[Placement], reduction: Reduction, k: int = DEFAULT_K
) -> np.ndarray:
    """The network input: float32 (n, N_FEATURES) rows [current view | projected view | extras]."""
    n = len(candidates)
    out = np.empty((n, N_FEATURES), dtype=np.float32)
    if n == 0:
        return out
    current = reduce_view(state, reduction)
    out[:, :VIEW_SIZE] = current.reshape(1, VIEW_SIZE)
    out[:, VIEW_SIZE : 2 * VIEW_SIZE] = project_views(state, current, candidates, reduction).reshape(n, VIEW_SIZE)
    out[:, 2 * VIEW_SIZE :] = extras(state, box, candidates, k)
    return out


def warm_up() -> None:
    """Compile (or load from cache) the reduction kernels on a tiny state."""
    state = ShipmentState(ContainerSpec(4, 3, 2), 2)
    box = Box(1, 1, 1)
    cands = [Placement(0, 0, 0, 0, 1, 1, 1, "lwh", -1.0), Placement(0, 1, 0, 0, 1, 1, 1, "lwh", -2.0)]
    for reduction in REDUCTIONS:
        candidate_features(state, box, cands, reduction)


# -- the model's contract ----------------------------------------------------------------------------


class ModelMismatch(ValueError):
    """The ONNX model's inputs do not match the features this module computes."""


def check_session_inputs(session: Any) -> None:
    """Raise ModelMismatch unless the session takes one float input INPUT_NAME of shape [K, N_FEATURES]."""
    inputs = session.get_inputs()
    if len(inputs) != 1 or inputs[0].name != INPUT_NAME:
        raise ModelMismatch(f"model inputs are {[i.name for i in inputs]}, expected [{INPUT_NAME!r}]")
    shape = list(inputs[0].shape)
    if len(shape) != 2 or shape[1] != N_FEATURES or isinstance(shape[0], int):
        raise ModelMismatch(f"model input {INPUT_NAME!r} has shape {shape}, expected [K (dynamic), {N_FEATURES}]")
    if inputs[0].type != "tensor(float)":
        raise ModelMismatch(f"model input {INPUT_NAME!r} has type {inputs[0].type}, expected tensor(float)")
