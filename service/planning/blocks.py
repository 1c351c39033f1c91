"""Block building: a construction for whole orders in a free sequence (offline packing).

Greedy sort-and-place (planners._greedy) decides one box at a time with the policy, and a policy that
sees one box cannot know that the next forty are the same: it may stand a 40 x 32 x 20 box on its
32 x 20 side in a 40 x 36 container, where two would have fitted side by side. Classic container
loading builds *blocks* instead: nx x ny x nz copies of one box in one orientation, placed as a unit
on a flat part of the floor or of the load (the block-building heuristics of container loading,
e.g. Eley 2002; Fanslau & Bortfeldt 2010).

Here, container after container:
- The anchors are the back-left corners of the flat regions of the top view (a cell whose level
  differs from its neighbour at x - 1 and at y - 1, or that touches the wall there), taken in the
  order of ANCHOR_ORDERS (lowest level first, or the wall nearest x = 0 first).
- At the first anchor that takes a block, every remaining kind of box, each allowed orientation and
  every count that fits the flat region at that level (its extent along x for each width, from the
  run lengths of the level) is scored by BLOCK_SCORES; the best block is placed box by box, bottom
  layer first, each through `ShipmentState.place`, so the engine checks every rule (support, payload,
  max_load) on its own. A box the engine refuses ends its block. An anchor that takes no block is dead.
- Piloted (`pilot` > 1, the pilot method of Duin & Voss 1999): at that anchor each of the `pilot` best
  blocks is placed on a copy, the container finished block by block without a pilot, and the block
  after which it holds the most volume is placed (until a deadline; then the best scored, as without).
- When no anchor of the container takes a block, the policy places what still fits there (a box may
  bridge a gap under the corners rule, which a block on a flat region never does), and the next
  container opens.
Every box of a block rests on the flat region or on the box of the same block under it, so the loading
order is executable. Boxes are "the same kind" when they are equal `Box` values (sizes, allowed
vertical dimensions, weight, max_load).
"""

from __future__ import annotations

import random
import time
from collections.abc import Callable, Sequence
from typing import NamedTuple, TypeVar, cast

import numpy as np
from numba import njit

from service.engine import Box, InvalidInput, Placement, ShipmentState, kernels
from service.policies import Policy

KINDS_FIRST = "kinds first"
ANCHOR_ORDERS: tuple[str, ...] = ("level", "wall", KINDS_FIRST)
"""How the next block is chosen. Container after container, at the first anchor that takes a block of
any kind: "level" = lowest z, then x, then y (floor by floor); "wall" = lowest x, then z, then y (walls
across the container's length, for long trucks). KINDS_FIRST: kind after kind, larger boxes first, each
into the first open container that takes a block of it (first-fit decreasing over several containers,
where filling one container at a time leaves the large boxes for the last ones)."""

BlockScore = Callable[[int, int, int], tuple[float, ...]]
"""(one box's volume, the block's volume, the volume it strands) -> key, higher is better. A block
strands the strip it leaves beside it on the flat region (along x, and along y where the region is as
long as the block) when the strip is narrower than any remaining box's narrowest side, and the space
above it when that is lower than any remaining box's lowest extent: nothing could go there."""

BLOCK_SCORES: tuple[tuple[str, BlockScore], ...] = (
    ("volume less stranded", lambda box, vol, stranded: (vol - stranded, vol)),
    ("largest box, volume less stranded", lambda box, vol, stranded: (box, vol - stranded)),
)
"""How the block at an anchor is chosen: the most volume net of what it strands; or the kind with the
largest boxes first (as sorting by volume does), then that. Measured on the tuning seeds (BR-like: 3
instances for each of 3, 8, 15 and 20 kinds, the better of "level" and "wall"; imm-like: 30 problems,
the best of the three orders), BR-like fill % / imm-like containers:
- the block's volume alone: 82.5 / 665 (12 randomised restarts: 86.3 %);
- net of the strips it strands: 86.0 / 656 (88.5 %); counting the strips twice: 85.0 / 658;
- net of the strips and of the space above (kept): 86.3 / 656 (88.8 %);
- the largest box first, then volume: 83.2 / 667; then volume net of strips and space above (kept):
  83.9 / 640 (85.9 %).
Scoring by the share of the flat region covered packed 10-20 points less. A pilot's finish
(_finish_volume, through _block_pass) computes these two keys itself: a new score needs its line there."""

RANDOM_TOP = 3
"""Blocks a randomised restart chooses among at each step, the i-th best with probability about
RANDOM_P^i (1 - RANDOM_P). Measured on BR-like instances of the tuning seeds, 16 restarts, 3 to 20 kinds:
3 / 0.5 packed 86.7 % on average, 5 / 0.5 86.4, 3 / 0.3 86.7, 8 / 0.7 86.3."""
RANDOM_P = 0.5


KIND_JITTER = 0.5
"""A randomised KINDS_FIRST build ranks the kinds by volume times a factor uniform in 1 -/+ this (on
imm-like instances of the tuning seeds, 30 problems, 24 builds each: 0 -> 657 containers, 0.3 -> 650,
0.6 -> 646, 1.0 -> 650, 2.0 -> 649)."""


class _TopView:
    """The anchors of one container's top view, kept up to date block by block: recomputing them over
    the whole heightmap at every step cost more than the rest of a step (a 587 x 233 truck is 137k
    cells, and a block changes a small part of it). Only valid while every change to the container's
    heights is reported to `changed` (the builds' own blocks; the policy fills a container's gaps only
    when the build is done with it)."""

    def __init__(self, hm: np.ndarray):
        self.corners: dict[tuple[int, int], int] = {}
        """(x, y) -> z of every back-left corner of a flat region."""
        self._runs: dict[tuple[int, int, int], np.ndarray] = {}
        """_runs_x at anchors asked before (kind after kind asks the same anchors again)."""
        self._find(hm, 0, 0, hm.shape[0], hm.shape[1])

    def changed(self, hm: np.ndarray, x0: int, y0: int, x1: int, y1: int, level: bool) -> None:
        """The heights changed at most in [x0, x1) x [y0, y1), all to one level where `level`: recompute
        the corners there and in the cells just past it (x = x1, y = y1), whose neighbours at x - 1 or
        y - 1 changed."""
        length, width = hm.shape
        xb, yb = min(x1 + 1, length), min(y1 + 1, width)
        for key in [k for k in self.corners if x0 <= k[0] < xb and y0 <= k[1] < yb]:
            del self.corners[key]
        # an anchor's runs read only hm[x:, y:]
        for anchor in [a for a in self._runs if a[0] < x1 and a[1] < y1]:
            del self._runs[anchor]
        if level:
            # every cell of a level rectangle but its first has a neighbour at x - 1 or y - 1 at the same
            # level, inside it: only the first, and the cells past it, need looking at (a whole block
            # leaves a level top, and is most of the area a build changes)
            self._find(hm, x0, y0, x0 + 1, y0 + 1)
            self._find(hm, x1, y0, xb, yb)
            self._find(hm, x0, y1, xb, yb)
        else:
            self._find(hm, x0, y0, xb, yb)

    def _find(self, hm: np.ndarray, x0: int, y0: int, x1: int, y1: int) -> None:
        """Add the corners in [x0, x1) x [y0, y1) (an empty range adds none)."""
        if x0 >= x1 or y0 >= y1:
            return
        for x, y, z in _corners(hm, x0, y0, x1, y1).tolist():
            self.corners[x, y] = z

    def runs(self, hm: np.ndarray, x: int, y: int, z: int) -> np.ndarray:
        """_runs_x(hm, x, y, z) (the caller does not change the array)."""
        found = self._runs.get((x, y, z))
        if found is None:
            found = self._runs[x, y, z] = _runs_x(hm, x, y, z)
        return found

    def anchors(self, dead: set[tuple[int, int, int]], order: str) -> list[tuple[int, int, int]]:
        """(x, y, z) back-left corners of flat regions, not dead, in `order` ("wall": x, z, y; else z, x,
        y; no two corners share (x, y), so the order is total)."""
        found = [(x, y, z) for (x, y), z in self.corners.items() if (x, y, z) not in dead]
        if order == "wall":
            found.sort(key=lambda a: (a[0], a[2], a[1]))
        else:
            found.sort(key=lambda a: (a[2], a[0], a[1]))
        return found


class _Shape(NamedTuple):
    """What the block search needs of a kind, worked out once per build."""

    extents: list[tuple[int, int, int, np.ndarray]]
    """(dx, dy, dz, extent row) of each orientation that fits the container (none: the kind fits none)."""
    narrowest: int
    """Its narrowest side in any orientation (the strips it could use)."""
    lowest: int
    """Its lowest extent in any orientation (the space above it could use)."""


Row = tuple[Box, list[int], _Shape]
"""(kind, its copies left, its shape)."""


class _Table(list[Row]):
    """The rows of a build's kinds, and what _options needs of all of them at once, worked out once: the
    kinds' narrowest sides and lowest extents, and every orientation's (dx, dy, dz, orientation index,
    kind index) in one array (a cut order's hundreds of distinct boxes, asked at every anchor)."""

    narrowest: np.ndarray
    """(kinds,) each kind's narrowest side."""
    lowest: np.ndarray
    """(kinds,) each kind's lowest extent."""
    orientations: np.ndarray
    """(orientations, 5) int64: dx, dy, dz, the orientation's index in its shape's extents, the kind's index."""
    lefts: list[list[int]]
    """Each row's list of copies left (the same lists: a build pops them)."""

    def __init__(self, rows: Sequence[Row]):
        super().__init__(rows)
        self.lefts = [left for _, left, _ in self]
        self.narrowest = np.array([shape.narrowest for _, _, shape in self], dtype=np.int64)
        self.lowest = np.array([shape.lowest for _, _, shape in self], dtype=np.int64)
        parts = [
            np.array([(dx, dy, dz, o, k) for o, (dx, dy, dz, _) in enumerate(shape.extents)], dtype=np.int64)
            for k, (_, _, shape) in enumerate(self)
            if shape.extents
        ]
        self.orientations = np.concatenate(parts) if parts else np.zeros((0, 5), dtype=np.int64)

    def counts(self) -> np.ndarray:
        """The copies left of each kind."""
        return np.array(list(map(len, self.lefts)), dtype=np.int64)


def _shapes(state: ShipmentState, kinds: dict[Box, list[int]]) -> _Table:
    """(kind, its copies left, its shape) in the order of `kinds`: the copies are the lists of `kinds`,
    so the table follows their pops."""
    table = []
    for kind, left in kinds.items():
        try:
            exts, _ = kind.fitting_extents(state.container)
        except InvalidInput:
            exts = np.zeros((0, 3), dtype=np.int64)
        fitting = [(int(e[0]), int(e[1]), int(e[2]), e) for e in exts]
        table.append((kind, left, _Shape(fitting, int(kind.extents[:, :2].min()), int(kind.extents[:, 2].min()))))
    return _Table(table)


Block = tuple[Box, np.ndarray, int, int, int]
"""(kind, extent row, nx, ny, nz): nx x ny x nz copies of the kind in one orientation."""
_Option = tuple[tuple[float, ...], int, Box, np.ndarray, int, int, int]

_KIND, _ORIENTATION, _NY = 1 << 40, 1 << 32, 1 << 16


def _position(kind: int, orientation: int, ny: int, nx: int) -> int:
    """Where an option comes in the enumeration (kind, orientation, ny, nx), negated: among options of
    equal keys the first enumerated is the largest."""
    return -(kind * _KIND + orientation * _ORIENTATION + ny * _NY + nx)


def _best_block(
    state: ShipmentState,
    runs: np.ndarray,
    z: int,
    kinds: _Table,
    score: BlockScore,
    rng: random.Random | None = None,
) -> Block | None:
    """The best (kind, extent, nx, ny, nz) for the flat region at level z whose staircase is `runs`
    (_runs_x), or None when no box fits it. With `rng`, one of the RANDOM_TOP best (a randomised
    restart)."""
    options = _options(state, runs, z, kinds, score, 1 if rng is None else RANDOM_TOP)
    if not options:
        return None
    if rng is None:
        best = options[0]
    else:
        i = 0
        while i < len(options) - 1 and rng.random() < RANDOM_P:
            i += 1
        best = options[i]
    _, _, kind, ext, nx, ny, nz = best
    return kind, ext, nx, ny, nz


def _best_blocks(
    state: ShipmentState, runs: np.ndarray, z: int, kinds: _Table, score: BlockScore, n: int
) -> list[Block]:
    """The n best blocks for the flat region (as _best_block), best first."""
    return [(kind, ext, nx, ny, nz) for _, _, kind, ext, nx, ny, nz in _options(state, runs, z, kinds, score, n)]


def _options(
    state: ShipmentState,
    runs: np.ndarray,
    z: int,
    kinds: _Table,
    score: BlockScore,
    top: int,
) -> list[_Option]:
    """The `top` best blocks that fit the flat region at level z whose staircase is `runs`, best first, as
    (key, position, kind, extent, nx, ny, nz): of every kind with copies left, each orientation and each
    count nx x ny x nz that fits (block_counts). The position (_position: the enumeration order) breaks
    ties, so no two options compare equal."""
    if len(runs) == 0:
        return []
    headroom = state.container.height - z
    found = block_counts(runs, headroom, kinds.orientations, kinds.counts(), kinds.narrowest, kinds.lowest)
    if not len(found):
        return []
    rows, ny, nx, nz, stranded = found.T
    dx, dy, dz, orientation_at, kind_at = kinds.orientations[rows].T
    box = dx * dy * dz
    # a score is arithmetic on its arguments, so over arrays it gives each key part as an array
    keys = cast(tuple[np.ndarray, ...], score(box, nx * ny * nz * box, stranded))
    position = cast(np.ndarray, _position(kind_at, orientation_at, ny, nx))  # elementwise
    best = np.lexsort((position, *reversed(keys)))[::-1][:top]
    out: list[_Option] = []
    for i in best.tolist():
        kind, _, shape = kinds[int(kind_at[i])]
        key = tuple(int(part[i]) for part in keys)
        ext = shape.extents[int(orientation_at[i])][3]
        out.append((key, int(position[i]), kind, ext, int(nx[i]), int(ny[i]), int(nz[i])))
    return out


@njit(cache=True, nogil=True)
def _widths_reaching(runs: np.ndarray, length: int) -> int:
    """How many of the (non-increasing) runs reach at least `length`: a leading stretch of them."""
    lo, hi = 0, len(runs)
    while lo < hi:
        mid = (lo + hi) // 2
        if runs[mid] >= length:
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit(cache=True, nogil=True)
def _block_pass(
    runs: np.ndarray,
    headroom: int,
    orientations: np.ndarray,
    counts: np.ndarray,
    narrowest: int,
    lowest: int,
    out: np.ndarray,
    write: bool,
    best_by: int = -1,
) -> int:
    """block_counts' enumeration: how many blocks fit, and with `write` each one's row into `out`. With
    best_by >= 0 only the best of them by BLOCK_SCORES[best_by] goes into out[0] (the first enumerated of
    equal keys, as _options breaks ties), and the count is 1 or 0 (_finish_volume)."""
    n_runs = len(runs)
    n = 0
    best0 = best1 = 0
    for r in range(orientations.shape[0]):
        dx, dy, dz = orientations[r, 0], orientations[r, 1], orientations[r, 2]
        copies = counts[orientations[r, 4]]
        nz_max = headroom // dz
        if copies < 1 or nz_max < 1 or dy > n_runs or runs[dy - 1] < dx:
            continue
        for ny in range(1, min(copies, n_runs // dy) + 1):
            ny_dy = ny * dy
            reach = runs[ny_dy - 1]
            nx_max = min(reach // dx, copies // ny)
            if nx_max < 1:
                break
            if not write:
                n += nx_max
                continue
            for nx in range(1, nx_max + 1):
                nz = min(copies // (nx * ny), nz_max)
                nx_dx = nx * dx
                side_x = reach - nx_dx
                side_y = _widths_reaching(runs, nx_dx) - ny_dy
                strip = 0
                if 0 < side_x < narrowest:
                    strip = side_x * ny_dy
                if 0 < side_y < narrowest:
                    strip += side_y * nx_dx
                nz_dz = nz * dz
                above = headroom - nz_dz
                stranded = strip * nz_dz
                if 0 < above < lowest:
                    stranded += above * nx_dx * ny_dy
                if best_by >= 0:
                    vol = nx * ny * nz * dx * dy * dz
                    k0, k1 = (vol - stranded, vol) if best_by == 0 else (dx * dy * dz, vol - stranded)
                    if n and (k0 < best0 or (k0 == best0 and k1 <= best1)):
                        continue
                    best0, best1, n = k0, k1, 0
                out[n, 0] = r
                out[n, 1] = ny
                out[n, 2] = nx
                out[n, 3] = nz
                out[n, 4] = stranded
                n += 1
    return n


@njit(cache=True, nogil=True)
def block_counts(
    runs: np.ndarray,
    headroom: int,
    orientations: np.ndarray,
    counts: np.ndarray,
    narrowest: np.ndarray,
    lowest: np.ndarray,
) -> np.ndarray:
    """Every block that fits the flat region whose staircase is `runs` (_runs_x) under `headroom`, in the
    enumeration order (kind, orientation, ny, nx), as rows (row of `orientations`, ny, nx, nz, stranded
    volume), int64. For each orientation row (dx, dy, dz, orientation, kind) of a kind with
    counts[kind] copies left: each ny x nx that the staircase holds and the copies allow, as high as the
    copies and the headroom allow (nz). Stranded: the strip beside the block on the region (along x, and
    along y where the region is as long as the block) where it is narrower than any remaining kind's
    narrowest side (`narrowest`, per kind), times the block's height, and the space above it where that
    is lower than any remaining kind's lowest extent (`lowest`): nothing could go there (BlockScore)."""
    empty = np.empty((0, 5), np.int64)
    alive = counts > 0
    if not alive.any():
        return empty
    narrow, low = narrowest[alive].min(), lowest[alive].min()
    out = np.empty((_block_pass(runs, headroom, orientations, counts, narrow, low, empty, False), 5), np.int64)
    _block_pass(runs, headroom, orientations, counts, narrow, low, out, True)
    return out


@njit(cache=True, nogil=True, inline="always")  # into both scans (numba IR), where it runs once per cell
def _corner_at(hm: np.ndarray, x: int, y: int) -> bool:
    """Whether (x, y) is a back-left corner of a flat region (a cell whose level differs from its
    neighbour at x - 1, or that touches the wall there, and from its neighbour at y - 1, or the wall)."""
    z = hm[x, y]
    return (x == 0 or hm[x - 1, y] != z) and (y == 0 or hm[x, y - 1] != z)


@njit(cache=True, nogil=True)
def _corners(hm: np.ndarray, x0: int, y0: int, x1: int, y1: int) -> np.ndarray:
    """(x, y, z) of each back-left corner of a flat region (_corner_at) in [x0, x1) x [y0, y1) of the top
    view, in row-major order, int64."""
    out = np.empty(((x1 - x0) * (y1 - y0), 3), np.int64)
    n = 0
    for x in range(x0, x1):
        for y in range(y0, y1):
            if _corner_at(hm, x, y):
                out[n, 0], out[n, 1], out[n, 2] = x, y, hm[x, y]
                n += 1
    return out[:n]


@njit(cache=True, nogil=True)
def _runs_x(hm: np.ndarray, x: int, y: int, z: int) -> np.ndarray:
    """For each width w = 1, 2, ...: how far along x from (x, y) the level stays z over the rows y..y+w-1
    (the staircase of the flat region at the anchor), int64; ends where it drops to 0."""
    length, width = hm.shape
    reach = 0
    while x + reach < length and hm[x + reach, y] == z:
        reach += 1
    widths = 0
    while y + widths < width and hm[x, y + widths] == z:
        widths += 1
    runs = np.empty(widths, np.int64)
    for w in range(widths):
        i = 1  # hm[x, y + w] is at z (widths)
        while i < reach and hm[x + i, y + w] == z:
            i += 1
        runs[w] = i
        reach = i  # the staircase never widens: the next row need not be read past it
    return runs


@njit(cache=True, nogil=True)
def _finish_volume(
    hm: np.ndarray,
    dead_z: np.ndarray,
    height: int,
    orientations: np.ndarray,
    counts: np.ndarray,
    narrowest: np.ndarray,
    lowest: np.ndarray,
    by_wall: bool,
    score_code: int,
    x: int,
    y: int,
    z: int,
    row: int,
    nx: int,
    ny: int,
    nz: int,
) -> int:
    """_finish on arrays: the volume that the block (orientation row `row`, nx x ny x nz) at (x, y, z)
    and then the plain build add to the top view `hm`. Changes hm, counts (copies left per kind) and
    dead_z (the level at which each cell's anchor is dead, -1 for none)."""
    length, width = hm.shape
    # the anchors (back-left corners of flat regions) as a list with each cell's index in it (-1: none)
    at = np.full((length, width), -1, np.int64)
    # room for an anchor in every cell: growing the arrays on demand made this scan 70 times slower
    cx = np.empty(length * width, np.int64)
    cy = np.empty(length * width, np.int64)
    keys = np.empty(length * width, np.int64)
    n = 0
    for i in range(length):
        for j in range(width):
            if _corner_at(hm, i, j):  # the stores inline: a helper writing them made the scan 70 times slower
                cx[n] = i
                cy[n] = j
                at[i, j] = n
                n += 1
    # the cells whose anchors a block changes (_TopView.changed): its first cell and those just past it
    ci = np.empty(length + width + 1, np.int64)
    cj = np.empty(length + width + 1, np.int64)
    volume = 0
    best = np.empty((1, 5), np.int64)
    while True:
        dx, dy, dz = orientations[row, 0], orientations[row, 1], orientations[row, 2]
        kind = orientations[row, 4]
        counts[kind] -= min(counts[kind], nx * ny * nz)
        volume += nx * ny * nz * dx * dy * dz
        x1, y1 = x + nx * dx, y + ny * dy
        hm[x:x1, y:y1] = z + nz * dz
        # the anchors there and just past it (_TopView.changed, a level rectangle)
        xb, yb = min(x1 + 1, length), min(y1 + 1, width)
        k = 0
        while k < n:  # the anchors are few, the rectangle's cells many
            i, j = cx[k], cy[k]
            if x <= i < xb and y <= j < yb:
                n -= 1
                cx[k] = cx[n]
                cy[k] = cy[n]
                at[cx[k], cy[k]] = k
                at[i, j] = -1
            else:
                k += 1
        # of the rectangle only its first cell can be one now, and the cells just past it
        ci[0] = x
        cj[0] = y
        m = 1
        if x1 < length:
            for j in range(y, yb):
                ci[m] = x1
                cj[m] = j
                m += 1
        if y1 < width:
            for i in range(x, xb):
                ci[m] = i
                cj[m] = y1
                m += 1
        for t in range(m):
            i, j = ci[t], cj[t]
            if at[i, j] < 0 and _corner_at(hm, i, j):
                cx[n] = i
                cy[n] = j
                at[i, j] = n
                n += 1
        alive = counts > 0
        if not alive.any():
            return volume
        narrow, low = narrowest[alive].min(), lowest[alive].min()
        # the live anchors in the build's order ("wall": x, z, y; else z, x, y), as one integer key each
        m = 0
        for k in range(n):
            i, j = cx[k], cy[k]
            level = hm[i, j]
            if dead_z[i, j] == level:
                continue
            if by_wall:
                keys[m] = (i * (height + 1) + level) * width + j
            else:
                keys[m] = (level * length + i) * width + j
            m += 1
        order = np.argsort(keys[:m])
        found = False
        for t in range(m):
            key = keys[order[t]]
            j = key % width
            i = key // width // (height + 1) if by_wall else key // width % length
            level = hm[i, j]
            if not _block_pass(_runs_x(hm, i, j, level), height - level, orientations, counts, narrow, low,
                               best, True, score_code):
                dead_z[i, j] = level
                continue
            row, ny, nx, nz = best[0, 0], best[0, 1], best[0, 2], best[0, 3]
            x, y, z = i, j, level
            found = True
            break
        if not found:
            return volume


def warm_up() -> None:
    """Compile (or load from cache) the block kernels with the argument types used at run time (the
    app's start-up and the image build call it, so that a first plan does not wait for a compile)."""
    hm = np.zeros((3, 2), dtype=np.int32)
    runs = _runs_x(hm, 0, 0, 0)
    _corners(hm, 0, 0, 3, 2)
    one = np.ones(1, dtype=np.int64)
    rows = np.array([[1, 1, 1, 0, 0]], dtype=np.int64)
    block_counts(runs, 2, rows, one, one, one)
    _finish_volume(hm, np.full((3, 2), -1, dtype=np.int64), 2, rows, np.full(1, 2, dtype=np.int64), one, one,
                   False, 0, 0, 0, 0, 0, 1, 1, 1)


def orientation_name(box: Box, ext: np.ndarray) -> str:
    """The name of the box's orientation whose extents are `ext` (dx, dy, dz)."""
    for o in box.orientations:
        if (o.dx, o.dy, o.dz) == (int(ext[0]), int(ext[1]), int(ext[2])):
            return o.name
    raise AssertionError("extent is not an orientation of the box")


def _heights(state: ShipmentState, c: int) -> np.ndarray:
    if c < state.n_open:
        return state.heights[c]
    return np.zeros((state.container.length, state.container.width), dtype=np.int32)


def _place_block(
    trial: ShipmentState,
    c: int,
    view: _TopView,
    anchor: tuple[int, int, int],
    block: tuple[Box, np.ndarray, int, int, int],
    left: list[int],
    steps: list[tuple[int, Placement]],
) -> int:
    """Place the block's boxes bottom layer first (each through the engine); how many it placed (a box
    the engine refuses ends the block). `view` (container c's) learns where the heights changed."""
    kind, ext, nx, ny, nz = block
    x, y, z = anchor
    dx, dy, dz = int(ext[0]), int(ext[1]), int(ext[2])
    name = orientation_name(kind, ext)
    placed = 0
    try:
        for k in range(nz):
            for i in range(nx):
                for j in range(ny):
                    p = Placement(c, x + i * dx, y + j * dy, z + k * dz, dx, dy, dz, name)
                    trial.place(p, kind)
                    steps.append((left.pop(), p))
                    placed += 1
    except InvalidInput:
        pass
    if placed:
        # a whole block leaves its footprint level at z + nz * dz (its top layer covers it)
        view.changed(trial.heights[c], x, y, x + nx * dx, y + ny * dy, placed == nx * ny * nz)
    return placed


def _fill_gaps(policy: Policy, trial: ShipmentState, kinds: dict[Box, list[int]],
               steps: list[tuple[int, Placement]], first: int = 0) -> None:
    """What still fits an open container, as the policy places it (larger boxes first). No remaining box
    fits an open container before `first` (the caller knows: their gaps were filled before, and their
    top views have not changed since), so a kind that has no resting place in the others, by the top views
    alone, is not asked of the policy: it would find none (a cut order asks this of hundreds of distinct
    boxes after each container, and the policy's fruitless search covers every open container)."""
    for kind in sorted(kinds, key=lambda b: -b.volume):
        left = kinds[kind]
        if left and not _rests_somewhere(trial, kind, first):
            continue
        while left:
            try:
                p = policy.choose(trial, kind)
            except InvalidInput:
                p = None
            if p is None or p.container >= trial.n_open:
                break
            trial.place(p, kind)
            steps.append((left.pop(), p))


def _rests_somewhere(trial: ShipmentState, kind: Box, first: int) -> bool:
    """Whether some orientation of `kind` has a resting place under the support rule (kernels.rests_anywhere,
    the engine's every-cell search stopping at the first; weights aside) in an open container from `first`
    on."""
    try:
        exts, _ = kind.fitting_extents(trial.container)
    except InvalidInput:
        return False
    height, support = trial.container.height, int(trial.support)
    for c in range(first, trial.n_open):
        hm = trial.heights[c]
        for e in exts:
            if kernels.rests_anywhere(hm, int(e[0]), int(e[1]), int(e[2]), height, support):
                return True
    return False


def build(
    policy: Policy,
    state: ShipmentState,
    boxes: Sequence[Box],
    anchor_order: str,
    score: BlockScore,
    rng: random.Random | None = None,
    pilot: int = 0,
    deadline: float | None = None,
) -> tuple[list[tuple[int, Placement]], list[int], ShipmentState]:
    """(steps, unplaced, state after them): the order built block by block (module docstring) on a copy
    of `state`. Only for a single container type (state.uniform). `pilot`, `deadline`: _by_container's
    (container after container only; kinds first ignores them)."""
    trial = state.copy()
    kinds = copies_by_kind(boxes)
    steps: list[tuple[int, Placement]] = []
    if anchor_order == KINDS_FIRST:
        _by_kind(trial, kinds, score, rng, steps)
        _fill_gaps(policy, trial, kinds, steps)
    else:
        _by_container(policy, trial, kinds, anchor_order, score, rng, steps, pilot, deadline)
    unplaced = sorted(i for left in kinds.values() for i in left)
    return steps, unplaced, trial


def copies_by_kind(boxes: Sequence[Box]) -> dict[Box, list[int]]:
    """Each kind of box (equal `Box` values) in the order it first appears, with the indices of its
    copies in `boxes`, the earliest listed last, so that pop() takes it."""
    kinds: dict[Box, list[int]] = {}
    for i, b in enumerate(boxes):
        kinds.setdefault(b, []).append(i)
    for left in kinds.values():
        left.reverse()
    return kinds


def _by_container(
    policy: Policy,
    trial: ShipmentState,
    kinds: dict[Box, list[int]],
    anchor_order: str,
    score: BlockScore,
    rng: random.Random | None,
    steps: list[tuple[int, Placement]],
    pilot: int = 0,
    deadline: float | None = None,
) -> None:
    """Container after container: the best block of any kind at the first anchor that takes one, until
    none does; then the policy fills the gaps and the next container opens. With pilot > 1, each of
    the `pilot` best blocks there is tried, the container then finished without a pilot, and the one
    that fills the container most is placed (until `deadline`, time.perf_counter())."""
    table = _shapes(trial, kinds)
    c = 0
    while any(kinds.values()) and c < trial.max_containers:
        view = _TopView(_heights(trial, c))
        _fill_container(trial, c, view, set(), kinds, table, anchor_order, score, rng, steps, pilot, deadline)
        if c >= trial.n_open:
            break  # a fresh container took nothing: what is left fits no container
        _fill_gaps(policy, trial, kinds, steps, c)
        c += 1


def _fill_container(
    trial: ShipmentState,
    c: int,
    view: _TopView,
    dead: set[tuple[int, int, int]],
    kinds: dict[Box, list[int]],
    table: _Table,
    anchor_order: str,
    score: BlockScore,
    rng: random.Random | None,
    steps: list[tuple[int, Placement]],
    pilot: int,
    deadline: float | None,
) -> None:
    """Blocks into container c until no anchor takes one (_by_container). `table` holds the lists of
    `kinds`; `dead` collects the anchors that take no block."""
    # the container's volume after the last piloted block and a plain finish: the plain finish places
    # next the block a pilot ranks first, so that block's finish is known without trying it again
    known: int | None = None

    def choose(runs: np.ndarray, anchor: tuple[int, int, int]) -> tuple[Block, int | None] | None:
        if pilot > 1 and (deadline is None or time.perf_counter() < deadline):
            options = _best_blocks(trial, runs, anchor[2], table, score, pilot)
            if not options:
                return None
            return _piloted(trial, c, dead, table, anchor_order, score, anchor, options, known)
        block = _best_block(trial, runs, anchor[2], table, score, rng)
        return None if block is None else (block, None)

    while any(kinds.values()):
        found = _first_taker(view, _heights(trial, c), dead, anchor_order, choose)
        if found is None:
            return
        anchor, (chosen, known) = found
        if not _place_block(trial, c, view, anchor, chosen, kinds[chosen[0]], steps):
            dead.add(anchor)
            known = None


T = TypeVar("T")


def _first_taker(
    view: _TopView,
    hm: np.ndarray,
    dead: set[tuple[int, int, int]],
    anchor_order: str,
    choose: Callable[[np.ndarray, tuple[int, int, int]], T | None],
) -> tuple[tuple[int, int, int], T] | None:
    """The first anchor (in `anchor_order`) for which choose(its runs, anchor) finds a block, and what
    it found; the anchors before it take none and are added to `dead`. None when no anchor takes one."""
    for anchor in view.anchors(dead, anchor_order):
        found = choose(view.runs(hm, *anchor), anchor)
        if found is not None:
            return anchor, found
        dead.add(anchor)
    return None


def _piloted(
    trial: ShipmentState,
    c: int,
    dead: set[tuple[int, int, int]],
    table: _Table,
    anchor_order: str,
    score: BlockScore,
    anchor: tuple[int, int, int],
    blocks: list[Block],
    known: int | None,
) -> tuple[Block, int | None]:
    """Of `blocks` (at least one) at `anchor`, the one after which container c, finished block by block
    without a pilot (_finish), holds the most volume (ties: the better scored), and that volume where
    it was worked out. `known`: the volume after the first of them, where the caller knows it (a lone
    block is the plain finish's next one, so it keeps `known`)."""
    if len(blocks) == 1:
        return blocks[0], known
    best: tuple[int, Block] | None = None
    for n, block in enumerate(blocks):
        if n == 0 and known is not None:
            value = known
        else:
            value = int(trial.packed_volume[c]) + _finish(trial, _heights(trial, c).copy(), dead, table,
                                                          anchor_order, score, anchor, block)
        if best is None or value > best[0]:
            best = (value, block)
    assert best is not None  # two blocks or more, each valued
    return best[1], best[0]


def _finish(
    state: ShipmentState,
    hm: np.ndarray,
    dead: set[tuple[int, int, int]],
    table: _Table,
    anchor_order: str,
    score: BlockScore,
    anchor: tuple[int, int, int],
    block: Block,
) -> int:
    """The volume `block` at `anchor` and then the plain build (_fill_container without a pilot) add to
    the container whose top view is `hm` (changed), its dead anchors `dead` and the copies left in
    `table` (neither changed), block by block on the top view (_finish_volume). A pilot's estimate on the
    top view alone: a block on a flat region is supported everywhere and below the roof, so without
    weights it is what the engine would place; with payload or max_load limits the engine may refuse
    part of a block, which only the real placement sees."""
    kind, ext, nx, ny, nz = block
    k = next(i for i, (b, _, _) in enumerate(table) if b is kind)
    o = table.orientations
    row = int(np.flatnonzero((o[:, 4] == k) & (o[:, 0] == ext[0]) & (o[:, 1] == ext[1]) & (o[:, 2] == ext[2]))[0])
    dead_z = np.full(hm.shape, -1, dtype=np.int64)
    for x, y, z in dead:
        if hm[x, y] == z:  # levels only rise: an anchor dead at a lower level never comes back
            dead_z[x, y] = z
    x, y, z = anchor
    return int(_finish_volume(hm, dead_z, state.container.height, o, table.counts(), table.narrowest,
                              table.lowest, anchor_order == "wall", _score_code(score), x, y, z, row, nx, ny, nz))


def _score_code(score: BlockScore) -> int:
    """The index of `score` in BLOCK_SCORES, which _finish_volume computes itself."""
    for i, (_, known) in enumerate(BLOCK_SCORES):
        if score is known:
            return i
    raise ValueError("a piloted build scores its blocks by one of BLOCK_SCORES")


def _by_kind(
    trial: ShipmentState,
    kinds: dict[Box, list[int]],
    score: BlockScore,
    rng: random.Random | None,
    steps: list[tuple[int, Placement]],
) -> None:
    """Kind after kind, larger boxes first (first-fit decreasing, with blocks; with `rng` the order is
    shaken by KIND_JITTER): each kind's blocks go to the first open container with an anchor (lowest
    level first) that takes one, a new container when none does."""
    def size(b: Box) -> tuple[float, int]:
        jitter = 1.0 if rng is None else rng.uniform(1 - KIND_JITTER, 1 + KIND_JITTER)
        return (-b.volume * jitter, -max(b.sides))

    rows = {row[0]: row for row in _shapes(trial, kinds)}
    views: dict[int, _TopView] = {}  # each container's, across the kinds (only blocks change it here)
    for kind in sorted(kinds, key=size):
        left = kinds[kind]
        only = _Table([rows[kind]])
        full: set[int] = set()  # containers with no anchor for this kind (flat regions only shrink)
        dead: dict[int, set[tuple[int, int, int]]] = {}
        while left:
            placed = 0
            for c in range(min(trial.n_open + 1, trial.max_containers)):
                if c in full:
                    continue
                hm = _heights(trial, c)
                gone = dead.setdefault(c, set())
                view = views.get(c)
                if view is None:
                    view = views[c] = _TopView(hm)
                for anchor in view.anchors(gone, "level"):
                    chosen = _best_block(trial, view.runs(hm, *anchor), anchor[2], only, score, rng)
                    if chosen is not None:
                        placed = _place_block(trial, c, view, anchor, chosen, left, steps)
                        if placed:
                            break
                    gone.add(anchor)
                if placed:
                    break
                full.add(c)
            if not placed:
                break  # not even a fresh container takes it
