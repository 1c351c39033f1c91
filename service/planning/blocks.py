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
- When no anchor of the container takes a block, the policy places what still fits there (a box may
  bridge a gap under the corners rule, which a block on a flat region never does), and the next
  container opens.
Every box of a block rests on the flat region or on the box of the same block under it, so the loading
order is executable. Boxes are "the same kind" when they are equal `Box` values (sizes, allowed
vertical dimensions, weight, max_load).
"""

from __future__ import annotations

import heapq
import random
from collections.abc import Callable, Sequence

import numpy as np

from service.engine import Box, InvalidInput, Placement, ShipmentState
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
Scoring by the share of the flat region covered packed 10-20 points less."""

RANDOM_TOP = 3
"""Blocks a randomised restart chooses among at each step, the i-th best with probability about
RANDOM_P^i (1 - RANDOM_P). Measured on BR-like instances of the tuning seeds, 16 restarts, 3 to 20 kinds:
3 / 0.5 packed 86.7 % on average, 5 / 0.5 86.4, 3 / 0.3 86.7, 8 / 0.7 86.3."""
RANDOM_P = 0.5


KIND_JITTER = 0.5
"""A randomised KINDS_FIRST build ranks the kinds by volume times a factor uniform in 1 -/+ this (on
imm-like instances of the tuning seeds, 30 problems, 24 builds each: 0 -> 657 containers, 0.3 -> 650,
0.6 -> 646, 1.0 -> 650, 2.0 -> 649)."""


def _anchors(hm: np.ndarray, dead: set[tuple[int, int, int]], order: str) -> list[tuple[int, int, int]]:
    """(x, y, z) back-left corners of flat regions, not dead, in `order`."""
    left = np.ones_like(hm, dtype=bool)
    left[1:, :] = hm[1:, :] != hm[:-1, :]
    back = np.ones_like(hm, dtype=bool)
    back[:, 1:] = hm[:, 1:] != hm[:, :-1]
    xs, ys = np.nonzero(left & back)
    zs = hm[xs, ys]
    keys = np.lexsort((ys, zs, xs)) if order == "wall" else np.lexsort((ys, xs, zs))
    out = []
    for k in keys:
        a = (int(xs[k]), int(ys[k]), int(zs[k]))
        if a not in dead:
            out.append(a)
    return out


def _runs_x(hm: np.ndarray, x: int, y: int, z: int) -> np.ndarray:
    """For each width w = 1, 2, ...: how far along x from (x, y) the level stays z over the rows y..y+w-1
    (the staircase of the flat region at the anchor); ends where it drops to 0."""
    level = hm[x:, y:] == z  # (L - x, W - y)
    # run length along x of each row's prefix of cells at level z
    not_level = ~level
    first_break = np.where(not_level.any(axis=0), not_level.argmax(axis=0), level.shape[0])
    runs = np.minimum.accumulate(first_break)
    stop = np.flatnonzero(runs == 0)
    return runs[: stop[0]] if stop.size else runs


def _best_block(
    state: ShipmentState,
    hm: np.ndarray,
    anchor: tuple[int, int, int],
    kinds: dict[Box, list[int]],
    score: BlockScore,
    rng: random.Random | None = None,
) -> tuple[Box, np.ndarray, int, int, int] | None:
    """The best (kind, extent, nx, ny, nz) at the anchor, or None when no box fits its flat region. With
    `rng`, one of the RANDOM_TOP best (a randomised restart)."""
    x, y, z = anchor
    runs = _runs_x(hm, x, y, z)
    if runs.size == 0:
        return None
    height = state.container.height
    # what any remaining box could still use: a strip narrower than `narrowest`, or a space lower than
    # `lowest`, is stranded
    narrowest = min(int(b.extents[:, :2].min()) for b, left in kinds.items() if left)
    lowest = min(int(b.extents[:, 2].min()) for b, left in kinds.items() if left)
    options: list[tuple[tuple[float, ...], int, Box, np.ndarray, int, int, int]] = []
    for kind, left in kinds.items():
        if not left:
            continue
        copies = len(left)
        try:
            exts, _ = kind.fitting_extents(state.container)
        except InvalidInput:
            continue
        for ext in exts:
            dx, dy, dz = int(ext[0]), int(ext[1]), int(ext[2])
            nz_max = (height - z) // dz
            if nz_max < 1 or dy > runs.size or runs[dy - 1] < dx:
                continue
            box_volume = dx * dy * dz
            for ny in range(1, min(copies, runs.size // dy) + 1):
                reach = int(runs[ny * dy - 1])
                nx_max = min(reach // dx, copies // ny)
                if nx_max < 1:
                    break
                for nx in range(1, nx_max + 1):
                    nz = min(nz_max, copies // (nx * ny))
                    vol = nx * ny * nz * box_volume
                    side_x, side_y = reach - nx * dx, int(np.count_nonzero(runs >= nx * dx)) - ny * dy
                    strip = (side_x * ny * dy if 0 < side_x < narrowest else 0) + (
                        side_y * nx * dx if 0 < side_y < narrowest else 0
                    )
                    above = height - z - nz * dz
                    stranded = strip * nz * dz + (above * nx * dx * ny * dy if 0 < above < lowest else 0)
                    key = score(box_volume, vol, stranded)
                    options.append((key, -len(options), kind, ext, nx, ny, nz))
    if not options:
        return None
    if rng is None:
        best = max(options, key=lambda o: o[:2])
    else:
        top = heapq.nlargest(RANDOM_TOP, options, key=lambda o: o[:2])
        i = 0
        while i < len(top) - 1 and rng.random() < RANDOM_P:
            i += 1
        best = top[i]
    _, _, kind, ext, nx, ny, nz = best
    return kind, ext, nx, ny, nz


def _orientation_name(box: Box, ext: np.ndarray) -> str:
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
    anchor: tuple[int, int, int],
    block: tuple[Box, np.ndarray, int, int, int],
    left: list[int],
    steps: list[tuple[int, Placement]],
) -> int:
    """Place the block's boxes bottom layer first (each through the engine); how many it placed (a box
    the engine refuses ends the block)."""
    kind, ext, nx, ny, nz = block
    x, y, z = anchor
    dx, dy, dz = int(ext[0]), int(ext[1]), int(ext[2])
    name = _orientation_name(kind, ext)
    placed = 0
    for k in range(nz):
        for i in range(nx):
            for j in range(ny):
                p = Placement(c, x + i * dx, y + j * dy, z + k * dz, dx, dy, dz, name)
                try:
                    trial.place(p, kind)
                except InvalidInput:
                    return placed
                steps.append((left.pop(), p))
                placed += 1
    return placed


def _fill_gaps(policy: Policy, trial: ShipmentState, kinds: dict[Box, list[int]],
               steps: list[tuple[int, Placement]]) -> None:
    """What still fits an open container, as the policy places it (larger boxes first)."""
    for kind in sorted(kinds, key=lambda b: -b.volume):
        left = kinds[kind]
        while left:
            try:
                p = policy.choose(trial, kind)
            except InvalidInput:
                p = None
            if p is None or p.container >= trial.n_open:
                break
            trial.place(p, kind)
            steps.append((left.pop(), p))


def build(
    policy: Policy,
    state: ShipmentState,
    boxes: Sequence[Box],
    anchor_order: str,
    score: BlockScore,
    rng: random.Random | None = None,
) -> tuple[list[tuple[int, Placement]], list[int], ShipmentState]:
    """(steps, unplaced, state after them): the order built block by block (module docstring) on a copy
    of `state`. Only for a single container type (state.uniform)."""
    trial = state.copy()
    kinds: dict[Box, list[int]] = {}
    for i, b in enumerate(boxes):
        kinds.setdefault(b, []).append(i)
    for left in kinds.values():
        left.reverse()  # pop() takes the earliest listed copy
    steps: list[tuple[int, Placement]] = []
    if anchor_order == KINDS_FIRST:
        _by_kind(trial, kinds, score, rng, steps)
        _fill_gaps(policy, trial, kinds, steps)
    else:
        _by_container(policy, trial, kinds, anchor_order, score, rng, steps)
    unplaced = sorted(i for left in kinds.values() for i in left)
    return steps, unplaced, trial


def _by_container(
    policy: Policy,
    trial: ShipmentState,
    kinds: dict[Box, list[int]],
    anchor_order: str,
    score: BlockScore,
    rng: random.Random | None,
    steps: list[tuple[int, Placement]],
) -> None:
    """Container after container: the best block of any kind at the first anchor that takes one, until
    none does; then the policy fills the gaps and the next container opens."""
    c = 0
    while any(kinds.values()) and c < trial.max_containers:
        dead: set[tuple[int, int, int]] = set()
        while any(kinds.values()):
            hm = _heights(trial, c)
            chosen = None
            for anchor in _anchors(hm, dead, anchor_order):
                chosen = _best_block(trial, hm, anchor, kinds, score, rng)
                if chosen is not None:
                    break
                dead.add(anchor)
            if chosen is None:
                break
            if not _place_block(trial, c, anchor, chosen, kinds[chosen[0]], steps):
                dead.add(anchor)
        if c >= trial.n_open:
            break  # a fresh container took nothing: what is left fits no container
        _fill_gaps(policy, trial, kinds, steps)
        c += 1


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

    for kind in sorted(kinds, key=size):
        left = kinds[kind]
        only = {kind: left}
        full: set[int] = set()  # containers with no anchor for this kind (flat regions only shrink)
        dead: dict[int, set[tuple[int, int, int]]] = {}
        while left:
            placed = 0
            for c in range(min(trial.n_open + 1, trial.max_containers)):
                if c in full:
                    continue
                hm = _heights(trial, c)
                gone = dead.setdefault(c, set())
                for anchor in _anchors(hm, gone, "level"):
                    chosen = _best_block(trial, hm, anchor, only, score, rng)
                    if chosen is not None:
                        placed = _place_block(trial, c, anchor, chosen, left, steps)
                        if placed:
                            break
                    gone.add(anchor)
                if placed:
                    break
                full.add(c)
            if not placed:
                break  # not even a fresh container takes it
