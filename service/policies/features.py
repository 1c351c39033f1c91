"""PackMan's input, in one place: the state reduction, the feature rows, the ONNX model's contract.

Serving (service.policies.packman) and training (training/) both import this module; it imports
nothing but the engine and WallE's seed weights (no torch, no ONNX Runtime).

Feature sets (a model's manifest names its own as "features"; a manifest without one is "v1"):

- "v1": the rows below, F = 2 * 800 + 12 = 1612 (the committed packman-*-v1/v2 models).
- "v2": the v1 row followed by SCORE_EXTRAS: the candidate's fourteen scale-free kernels.FEATURES
  (feature_score's own terms; "ij" measured inside the candidate's container, (x + y) / (L + W), so
  it stays in [0, 1] for any container count), its ranking score (feature_score's weighted sum when
  the candidates are feature_score's) and that score minus the best candidate's, F = 1628. In v2
  the extra "stability_norm" is recomputed from the seed's S (walle_stability) whatever policy
  ranked the candidates, so it means the same for every candidate policy.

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

from service.engine import Box, ContainerSpec, Placement, ShipmentState, kernels

from .walle import DEFAULT_ALPHAS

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
"""F of feature set "v1"."""
SCORE_EXTRAS = (*(f"fs_{name}" for name in kernels.FEATURES), "score", "score_gap")
"""What feature set "v2" appends to a v1 row, in this order."""
HISTORY = 4
"""Past placements in a "v3" row (the seed's past four frames)."""
HISTORY_TERMS = ("present", "lined_x", "y_over_W", "z_over_H", "dx_over_L", "dy_over_W", "dz_over_H", "touches")
HISTORY_EXTRAS = tuple(f"past{j + 1}_{name}" for j in range(HISTORY) for name in HISTORY_TERMS)
"""What feature set "v3" appends to a v2 row, in this order (past1 the most recent placement)."""
FeatureSet = Literal["v1", "v2", "v3"]
FEATURE_SETS: tuple[FeatureSet, ...] = ("v1", "v2", "v3")
_SEED_ALPHAS = np.asarray(DEFAULT_ALPHAS, dtype=np.float64)
DEFAULT_K = 10
INPUT_NAME = "candidates"
OUTPUT_NAME = "q"

_MODE = {"max": 0, "aggregate": 1}


def check_feature_set(feature_set: str) -> FeatureSet:
    if feature_set not in FEATURE_SETS:
        raise ValueError(f"feature set must be one of {FEATURE_SETS}, got {feature_set!r}")
    return feature_set


def n_features(feature_set: str = "v1") -> int:
    """F, the row width, of a feature set."""
    return 2 * VIEW_SIZE + len(extra_names(feature_set))


def extra_names(feature_set: str) -> tuple[str, ...]:
    """The names of a feature set's extras, in row order (what follows the two views)."""
    check_feature_set(feature_set)
    return EXTRAS + (SCORE_EXTRAS if feature_set != "v1" else ()) + (HISTORY_EXTRAS if feature_set == "v3" else ())


def extends(wider: str, feature_set: str) -> bool:
    """Whether every row of feature set `wider` begins with the row of `feature_set` for the same
    candidate (a set extends itself; "v3" extends "v2"; "v2" does not extend "v1", whose stability term
    it recomputes)."""
    return wider == feature_set or (wider, feature_set) == ("v3", "v2")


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


@njit(cache=True, nogil=True)
def _score_rows(heights: np.ndarray, height: int, alphas: np.ndarray, cands: np.ndarray, out: np.ndarray) -> None:
    """Per candidate row (c, x, y, z, dx, dy, dz): out[k, :N] = kernels.FEATURES measured inside its
    container (c = 0 for the "ij" term), out[k, N] = the seed's S."""
    n_terms = out.shape[1] - 1
    for k in range(cands.shape[0]):
        c, x, y, z, dx, dy, dz = cands[k, 0], cands[k, 1], cands[k, 2], cands[k, 3], cands[k, 4], cands[k, 5], cands[
            k, 6
        ]
        kernels.placement_features(heights[c], 0, x, y, z, dx, dy, dz, height, out[k, :n_terms])
        out[k, n_terms] = kernels.stability_score(heights[c], c, x, y, z, dx, dy, dz, alphas)


def _placement_rows(candidates: Sequence[Placement]) -> np.ndarray:
    return np.array([(p.container, p.x, p.y, p.z, p.dx, p.dy, p.dz) for p in candidates], dtype=np.int64).reshape(
        -1, 7
    )


def walle_stability(state: ShipmentState, candidates: Sequence[Placement]) -> np.ndarray:
    """The seed's S of each candidate (what WallESeed's ranking would score it), float64 (n,)."""
    out = np.empty((len(candidates), kernels.N_FEATURES + 1), dtype=np.float64)
    _score_rows(state.heights, state.container.height, _SEED_ALPHAS, _placement_rows(candidates), out)
    return out[:, -1].copy()


def extras(
    state: ShipmentState, box: Box, candidates: Sequence[Placement], k: int, feature_set: FeatureSet = "v1"
) -> np.ndarray:
    """The extra features (extra_names(feature_set): EXTRAS, then SCORE_EXTRAS from "v2", then
    HISTORY_EXTRAS in "v3"), float32 (n, F - 2 * VIEW_SIZE)."""
    spec = state.container
    scored = feature_set != "v1"
    terms = np.empty((len(candidates), kernels.N_FEATURES + 1), dtype=np.float64)
    if scored and candidates:
        _score_rows(state.heights, spec.height, _SEED_ALPHAS, _placement_rows(candidates), terms)
    n_lined = state.max_containers * spec.length
    rows = []
    best = candidates[0].score if candidates and candidates[0].score is not None else 0.0
    past = state.placements[-HISTORY:][::-1] if feature_set == "v3" else []
    history = [_past_terms(q, spec, n_lined) for q in past]
    absent = [0.0] * len(HISTORY_TERMS) * (HISTORY - len(past)) if feature_set == "v3" else []
    for rank, p in enumerate(candidates):
        if scored:
            s_norm = float(terms[rank, -1]) / (spec.height * 2 * (p.dx + p.dy))
        else:
            s_norm = stability_norm(p, spec.height)
        row = [
            p.dx / spec.length,
            p.dy / spec.width,
            p.dz / spec.height,
            p.z / spec.height,
            (p.z + p.dz) / spec.height,
            (p.container * spec.length + p.x) / n_lined,
            p.y / spec.width,
            float(p.container >= state.n_open),
            s_norm,
            rank / k,
            box.volume / spec.volume,
            state.n_open / state.max_containers,
        ]
        if scored:
            score = p.score if p.score is not None else 0.0
            row += [*terms[rank, :-1].tolist(), score, score - best]
        for q, terms_q in zip(past, history, strict=True):
            row += [*terms_q, float(touches(p, q))]
        rows.append(row + absent)
    width = n_features(feature_set) - 2 * VIEW_SIZE
    return np.array(rows, dtype=np.float32).reshape(-1, width)


def _past_terms(q: Placement, spec: ContainerSpec, n_lined: int) -> list[float]:
    """HISTORY_TERMS of one past placement but the last ("touches"), which each candidate adds."""
    return [
        1.0,
        (q.container * spec.length + q.x) / n_lined,
        q.y / spec.width,
        q.z / spec.height,
        q.dx / spec.length,
        q.dy / spec.width,
        q.dz / spec.height,
    ]


def touches(a: Placement, b: Placement) -> bool:
    """Whether two placements in one container share a face of positive area (side by side, or one
    resting on the other): on one axis their intervals meet end to start, on the other two they overlap."""
    if a.container != b.container:
        return False
    met = overlapping = 0
    for a0, da, b0, db in ((a.x, a.dx, b.x, b.dx), (a.y, a.dy, b.y, b.dy), (a.z, a.dz, b.z, b.dz)):
        if a0 + da == b0 or b0 + db == a0:
            met += 1
        elif a0 < b0 + db and b0 < a0 + da:
            overlapping += 1
    return met == 1 and overlapping == 2


def candidate_features(
    state: ShipmentState,
    box: Box,
    candidates: Sequence[Placement],
    reduction: Reduction,
    k: int = DEFAULT_K,
    feature_set: FeatureSet = "v1",
) -> np.ndarray:
    """The network input: float32 (n, F) rows [current view | projected view | extras], F = n_features(feature_set)."""
    n = len(candidates)
    out = np.empty((n, n_features(feature_set)), dtype=np.float32)
    if n == 0:
        return out
    current = reduce_view(state, reduction)
    out[:, :VIEW_SIZE] = current.reshape(1, VIEW_SIZE)
    out[:, VIEW_SIZE : 2 * VIEW_SIZE] = project_views(state, current, candidates, reduction).reshape(n, VIEW_SIZE)
    out[:, 2 * VIEW_SIZE :] = extras(state, box, candidates, k, feature_set)
    return out


def warm_up() -> None:
    """Compile (or load from cache) the reduction kernels on a tiny state."""
    state = ShipmentState(ContainerSpec(4, 3, 2), 2)
    box = Box(1, 1, 1)
    cands = [Placement(0, 0, 0, 0, 1, 1, 1, "lwh", -1.0), Placement(0, 1, 0, 0, 1, 1, 1, "lwh", -2.0)]
    for reduction in REDUCTIONS:
        for feature_set in FEATURE_SETS:
            candidate_features(state, box, cands, reduction, feature_set=feature_set)


# -- the model's contract ----------------------------------------------------------------------------


def pick(q: np.ndarray, min_advantage: float = 0.0) -> int:
    """The candidate a model's Q values choose: the argmax (ties to the better rank), but the ranking
    policy's own first candidate unless the argmax beats it by more than `min_advantage` (a model's
    manifest field, 0 when absent: then exactly the argmax). A cloned network is unsure where its
    teacher's choice depended on boxes it cannot see; the threshold keeps those decisions the heuristic's."""
    best = int(np.argmax(q))
    return best if float(q[best] - q[0]) > min_advantage else 0


def keeps_up(box: Box) -> bool:
    """The box may stand on one face only (`vertical` names one dimension: this side up), the class of
    box a manifest's "min_advantage_fixed_up" applies to."""
    return len(box.vertical) == 1


def threshold_for(box: Box, min_advantage: float, min_advantage_fixed_up: float | None) -> float:
    """The min_advantage that `pick` applies to `box`: the fixed-up one for a box that keeps one side up,
    where the manifest has one, else the model's single threshold."""
    return min_advantage_fixed_up if min_advantage_fixed_up is not None and keeps_up(box) else min_advantage


class ModelMismatch(ValueError):
    """The ONNX model's inputs do not match the features this module computes."""


CANDIDATES = ("walle_seed", "feature_score")
"""The policies a model's manifest may name as its candidates ("candidates"; service.policies.packman
builds them)."""


def manifest_contract(manifest: dict[str, Any]) -> tuple[FeatureSet, str]:
    """(feature set, candidate policy) a manifest declares: "features" ("v1" when absent) and
    "candidates" ("walle_seed" when absent: what every model before these fields was trained on).
    ModelMismatch for a value this code does not know."""
    feature_set = str(manifest.get("features", "v1"))
    if feature_set not in FEATURE_SETS:
        raise ModelMismatch(f"manifest features must be one of {FEATURE_SETS}, got {feature_set!r}")
    candidates = str(manifest.get("candidates", CANDIDATES[0]))
    if candidates not in CANDIDATES:
        raise ModelMismatch(f"manifest candidates must be one of {CANDIDATES}, got {candidates!r}")
    manifest_thresholds(manifest)
    return check_feature_set(feature_set), candidates


def manifest_thresholds(manifest: dict[str, Any]) -> tuple[float, float | None]:
    """("min_advantage", "min_advantage_fixed_up") of a manifest: 0 and None when absent (`pick`,
    `threshold_for`). ModelMismatch for a value that is not a finite number >= 0."""
    out: list[float | None] = []
    for name, default in (("min_advantage", 0.0), ("min_advantage_fixed_up", None)):
        value = manifest.get(name, default)
        if value is None:
            out.append(None)
            continue
        if isinstance(value, bool) or not isinstance(value, int | float) or not np.isfinite(value) or value < 0:
            raise ModelMismatch(f"manifest {name} must be a finite number >= 0, got {value!r}")
        out.append(float(value))
    assert out[0] is not None
    return out[0], out[1]


def check_session_inputs(session: Any, feature_set: str = "v1") -> None:
    """Raise ModelMismatch unless the session takes one float input INPUT_NAME of shape [K, F], F the
    feature set's n_features."""
    try:
        width = n_features(feature_set)
    except ValueError as exc:
        raise ModelMismatch(str(exc)) from None
    inputs = session.get_inputs()
    if len(inputs) != 1 or inputs[0].name != INPUT_NAME:
        raise ModelMismatch(f"model inputs are {[i.name for i in inputs]}, expected [{INPUT_NAME!r}]")
    shape = list(inputs[0].shape)
    if len(shape) != 2 or shape[1] != width or isinstance(shape[0], int):
        raise ModelMismatch(
            f"model input {INPUT_NAME!r} has shape {shape}, expected [K (dynamic), {width}] (features {feature_set})"
        )
    if inputs[0].type != "tensor(float)":
        raise ModelMismatch(f"model input {INPUT_NAME!r} has type {inputs[0].type}, expected tensor(float)")
