"""Guillotine fills: one empty container packed as well as a guillotine layout of layers allows.

A dynamic programme over sub-cuboids (l, w, h) of the container, sizes normalised down to the
lengths that sums of box sides can make along each axis (the raster points of container loading):
- a vertical cut along x or y at a raster point splits it into two sub-cuboids side by side, each
  packed on its own, both standing on the same flat floor;
- a layer: nx x ny copies of one box in one orientation on the floor of the sub-cuboid, from its
  back-left corner, and above them the sub-cuboid over their footprint (its floor is their flat top).
There is no horizontal cut: a sub-cuboid stands only on a flat floor or a whole layer, so every box
rests with its whole footprint on one level (supported under every rule). The programme is unbounded
(it does not count copies): a layout that needs more copies of a kind than there are is realised only
in part (`realise`), through the engine, skipping what is missing and what would then hang.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np

from service.engine import Box, ContainerSpec, InvalidInput, Placement, ShipmentState, kernels

from .blocks import copies_by_kind, orientation_name

MAX_STATES = 20000
"""Sub-cuboids the programme may value before it gives up (its cost grows with the raster's size)."""

_Orientation = tuple[int, int, int, int, str]
"""(kind index, dx, dy, dz, orientation name)."""
_Choice = tuple[str, int] | tuple[_Orientation, int, int] | None
"""How a sub-cuboid is packed: ("x" or "y", the cut's position), (orientation, nx, ny) for a layer,
or None (empty)."""


def _floor(dim: int, sides: set[int]) -> list[int]:
    """For each length v in 0..dim the largest sum of `sides` (each any number of times) <= v, 0 where
    there is none (kernels.reach_floor): a sub-cuboid of side v holds what one of that side holds."""
    return kernels.reach_floor(np.array(sorted(sides), dtype=np.int64), dim).tolist()


def _raster(floor: list[int]) -> list[int]:
    """The raster points: the lengths 1.. that sums of the sides make exactly, ascending."""
    return [v for v in range(1, len(floor)) if floor[v] == v]


def orientations(kinds: Sequence[Box], spec: ContainerSpec) -> list[_Orientation]:
    """Each kind's orientations that fit an empty `spec`, as (kind index, dx, dy, dz, name)."""
    out: list[_Orientation] = []
    for k, kind in enumerate(kinds):
        try:
            exts, _ = kind.fitting_extents(spec)
        except InvalidInput:
            continue
        out += [(k, int(e[0]), int(e[1]), int(e[2]), orientation_name(kind, e)) for e in exts]
    return out


class _TooLarge(Exception):
    pass


def layout(
    length: int,
    width: int,
    height: int,
    orientations: Sequence[_Orientation],
    deadline: float | None = None,
    values: Sequence[float] | None = None,
) -> list[tuple[int, int, int, int, int, int, int, str]] | None:
    """The best guillotine layout (module docstring) as (kind, x, y, z, dx, dy, dz, name), bottom layers
    first; None when it would value more than MAX_STATES sub-cuboids or pass `deadline`. Best: the most
    volume, or with `values` (one per kind index) the most value, a box of kind k worth values[k]
    (columns.py prices kinds so)."""
    fx = _floor(length, {o[1] for o in orientations})
    fy = _floor(width, {o[2] for o in orientations})
    fz = _floor(height, {o[3] for o in orientations})
    rx, ry = _raster(fx), _raster(fy)

    memo: dict[tuple[int, int, int], tuple[float, _Choice]] = {}

    def value(sx: int, sy: int, sz: int) -> float:
        """The most volume (value) a guillotine layout packs into a sub-cuboid of sx x sy x sz (memo)."""
        if sx == 0 or sy == 0 or sz == 0:
            return 0
        found = memo.get((sx, sy, sz))
        if found is not None:
            return found[0]
        if len(memo) >= MAX_STATES or (deadline is not None and time.perf_counter() > deadline):
            raise _TooLarge
        best: tuple[float, _Choice] = (0, None)
        for o in orientations:
            k, dx, dy, dz, _ = o
            if dx <= sx and dy <= sy and dz <= sz:
                nx, ny = sx // dx, sy // dy
                unit = dx * dy * dz if values is None else values[k]
                v = nx * ny * unit + value(fx[nx * dx], fy[ny * dy], fz[sz - dz])
                if v > best[0]:
                    best = (v, (o, nx, ny))
        for p in rx:
            if p > sx // 2:
                break
            v = value(p, sy, sz) + value(fx[sx - p], sy, sz)
            if v > best[0]:
                best = (v, ("x", p))
        for p in ry:
            if p > sy // 2:
                break
            v = value(sx, p, sz) + value(sx, fy[sy - p], sz)
            if v > best[0]:
                best = (v, ("y", p))
        memo[sx, sy, sz] = best
        return best[0]

    out: list[tuple[int, int, int, int, int, int, int, str]] = []

    def emit(sx: int, sy: int, sz: int, x: int, y: int, z: int) -> None:
        """The chosen layout of the sub-cuboid at (x, y, z) into `out`."""
        if sx == 0 or sy == 0 or sz == 0:
            return
        how = memo[sx, sy, sz][1]
        if how is None:
            return
        if len(how) == 2:
            axis, at = how
            if axis == "x":
                emit(at, sy, sz, x, y, z)
                emit(fx[sx - at], sy, sz, x + at, y, z)
            else:
                emit(sx, at, sz, x, y, z)
                emit(sx, fy[sy - at], sz, x, y + at, z)
        else:
            (k, dx, dy, dz, name), nx, ny = how
            out.extend((k, x + i * dx, y + j * dy, z, dx, dy, dz, name) for i in range(nx) for j in range(ny))
            emit(fx[nx * dx], fy[ny * dy], fz[sz - dz], x, y, z + dz)

    l0, w0, h0 = fx[length], fy[width], fz[height]
    try:
        value(l0, w0, h0)
    except _TooLarge:
        return None
    emit(l0, w0, h0, 0, 0, 0)
    out.sort(key=lambda b: (b[3], b[1], b[2]))
    return out


def fills(
    empty: ShipmentState, offered: Sequence[Box], deadline: float | None = None
) -> list[list[tuple[int, Placement]]]:
    """Guillotine fills of `empty` (an empty one-container state, not changed) from `offered`, as steps
    (index into offered, placement): the layout over every kind, and, where there are more than two, over
    every kind but one (so that a kind the best layout crowds out gets containers of its own mix), each
    realised with the copies there are. A layout past MAX_STATES or `deadline` gives none."""
    copies = copies_by_kind(offered)
    kinds = list(copies)
    spec = empty.container
    every = orientations(kinds, spec)
    subsets = [set(range(len(kinds)))]
    if len(kinds) > 2:
        subsets += [set(range(len(kinds))) - {k} for k in range(len(kinds))]
    out = []
    for keep in subsets:
        found = layout(spec.length, spec.width, spec.height, [o for o in every if o[0] in keep], deadline)
        if found is None:
            continue
        steps = realise(empty, found, [list(copies[kind]) for kind in kinds], offered)
        if steps:
            out.append(steps)
    return out


def realise(
    empty: ShipmentState,
    boxes: Sequence[tuple[int, int, int, int, int, int, int, str]],
    copies: list[list[int]],
    offered: Sequence[Box],
) -> list[tuple[int, Placement]]:
    """The layout's boxes (kind, x, y, z, dx, dy, dz, name) placed in order through the engine on a copy
    of `empty`, each kind's copies (indices into `offered`) popped from `copies` while they last; a box
    whose kind has run out, or that the engine refuses (it would hang where a missing box was), is left
    out."""
    trial = empty.copy()
    steps: list[tuple[int, Placement]] = []
    for k, x, y, z, dx, dy, dz, name in boxes:
        if not copies[k]:
            continue
        p = Placement(0, x, y, z, dx, dy, dz, name)
        try:
            trial.place(p, offered[copies[k][-1]])
        except InvalidInput:
            continue
        steps.append((copies[k].pop(), p))
    return steps
