"""Independent replay checker: the packing rules written again, from the specification, in plain
Python and a voxel grid, sharing no code with service/engine. Every test that wants to know
whether a sequence of placements is legal asks this module, never the engine.

Rules checked for each placement, in order:
- the container index is an opened one or the next one (containers open in order, at most
  max_containers);
- the footprint lies inside the container and z + dz <= H;
- z equals the highest column under the footprint (rests on what is under it, never floats,
  never below a placed box);
- support: "corners" -> the four footprint corner columns are at z; "full" -> every column is at z;
  "none" -> nothing more;
- no voxel of the box is already occupied (no 3D overlap), which also proves nothing went under a
  placed box;
- where the box is given, the extent is one of its allowed orientations (an allowed dimension up);
- weights (kg, where boxes are given): a container's boxes weigh at most `max_weight` (its payload);
  and no box carries more than its max_load. What a box carries is recomputed from scratch after every
  placement, from the voxels: a box rests on the boxes owning the voxels right under its bottom, its
  weight and everything it carries split among them in proportion to those voxels, boxes taken from
  the top of the log down (a box is only ever above boxes placed before it).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

SIDES = ("length", "width", "height")


@dataclass(frozen=True)
class Placed:
    container: int
    x: int
    y: int
    z: int
    dx: int
    dy: int
    dz: int


@dataclass(frozen=True)
class GivenBox:
    length: int
    width: int
    height: int
    vertical: frozenset[str] = frozenset(SIDES)
    weight: float = 0.0
    max_load: float | None = None  # None: unlimited; 0: fragile


TOLERANCE_KG = 1e-5
"""A load may be over its limit by this much before the checker calls it broken: float sums of shares
done in another order differ in the last bits (the engine allows 1e-6 kg)."""


def allowed_extents(box: GivenBox) -> set[tuple[int, int, int]]:
    sides = {"length": box.length, "width": box.width, "height": box.height}
    out = set()
    for up in box.vertical:
        a, b = (sides[s] for s in SIDES if s != up)
        out.add((a, b, sides[up]))
        out.add((b, a, sides[up]))
    return out


class ReplayError(AssertionError):
    pass


def replay(
    container: tuple[int, int, int],
    placements: Iterable[Placed | Sequence[int]],
    support: str = "corners",
    max_containers: int | None = None,
    boxes: Sequence[GivenBox | None] | None = None,
    max_weight: float | None = None,
    kinds: Sequence[tuple[int, int, int, float | None]] | None = None,
) -> list[np.ndarray]:
    """Replay placements; raise ReplayError at the first broken rule. Returns the voxel grids.

    kinds: per container (by index) its own (length, width, height, max_weight), for a shipment of several
    container types; `container` and `max_weight` then go unused."""
    grids: list[np.ndarray] = []
    sizes: list[tuple[int, int, int]] = []
    payloads: list[float | None] = []
    owners: list[np.ndarray] = []  # per container: which placement fills each voxel, -1 none
    rests_on: list[dict[int, float]] = []  # per placement: placement -> share of its bottom's contact
    weights: list[float] = []
    limits: list[float | None] = []
    held: list[float] = []  # kg per container
    for n, raw in enumerate(placements):
        p = raw if isinstance(raw, Placed) else Placed(*(int(v) for v in raw))
        where = f"placement #{n} {p}"
        if p.container == len(grids):
            if max_containers is not None and len(grids) >= max_containers:
                raise ReplayError(f"{where}: opens container {p.container} beyond max_containers={max_containers}")
            if kinds is not None:
                if p.container >= len(kinds):
                    raise ReplayError(f"{where}: container {p.container} has no type")
                *size, payload = kinds[p.container]
                sizes.append((int(size[0]), int(size[1]), int(size[2])))
                payloads.append(payload)
            else:
                sizes.append(container)
                payloads.append(max_weight)
            grids.append(np.zeros(sizes[-1], dtype=bool))
            owners.append(np.full(sizes[-1], -1, dtype=np.int64))
            held.append(0.0)
        elif not 0 <= p.container < len(grids):
            raise ReplayError(f"{where}: container {p.container} is neither open nor the next one ({len(grids)})")
        if min(p.dx, p.dy, p.dz) < 1:
            raise ReplayError(f"{where}: empty extent")
        length, width, height = sizes[p.container]
        if p.x < 0 or p.y < 0 or p.z < 0 or p.x + p.dx > length or p.y + p.dy > width or p.z + p.dz > height:
            raise ReplayError(f"{where}: outside the container {sizes[p.container]}")
        grid = grids[p.container]
        # column heights from the voxels: one past the highest occupied voxel
        cols = grid[p.x : p.x + p.dx, p.y : p.y + p.dy, :]
        occupied = cols.any(axis=2)
        top_index = height - np.argmax(cols[:, :, ::-1], axis=2)
        column = np.where(occupied, top_index, 0)
        if int(column.max()) != p.z:
            raise ReplayError(f"{where}: z={p.z} but the highest column under the footprint is {int(column.max())}")
        if support == "corners":
            corners = [column[0, 0], column[-1, 0], column[0, -1], column[-1, -1]]
            if any(int(c) != p.z for c in corners):
                raise ReplayError(f"{where}: corner columns {corners} not all at z={p.z}")
        elif support == "full":
            if int(column.min()) != p.z:
                raise ReplayError(f"{where}: not fully supported (lowest column {int(column.min())}, z={p.z})")
        elif support != "none":
            raise ValueError(f"unknown support rule {support!r}")
        block = grid[p.x : p.x + p.dx, p.y : p.y + p.dy, p.z : p.z + p.dz]
        if block.any():
            raise ReplayError(f"{where}: overlaps an already placed box")
        if boxes is not None and n < len(boxes) and boxes[n] is not None:
            box = boxes[n]
            assert box is not None
            if (p.dx, p.dy, p.dz) not in allowed_extents(box):
                raise ReplayError(f"{where}: extent is not an allowed orientation of {box}")
        given = boxes[n] if boxes is not None and n < len(boxes) else None
        weight = 0.0 if given is None else float(given.weight)
        held[p.container] += weight
        payload = payloads[p.container]
        if payload is not None and held[p.container] > payload + TOLERANCE_KG:
            raise ReplayError(
                f"{where}: container {p.container} holds {held[p.container]} kg, over its payload {payload} kg"
            )
        under: dict[int, int] = {}
        if p.z > 0:
            layer = owners[p.container][p.x : p.x + p.dx, p.y : p.y + p.dy, p.z - 1]
            for owner in layer[layer >= 0].tolist():
                under[owner] = under.get(owner, 0) + 1
        touching = sum(under.values())
        rests_on.append({o: cells / touching for o, cells in under.items()})
        weights.append(weight)
        limits.append(None if given is None else given.max_load)
        _check_loads(where, rests_on, weights, limits)
        block[...] = True
        owners[p.container][p.x : p.x + p.dx, p.y : p.y + p.dy, p.z : p.z + p.dz] = n
    return grids


def loads(rests_on: Sequence[dict[int, float]], weights: Sequence[float]) -> list[float]:
    """What each placed box carries (kg): the weight of everything above it, passed down by contact."""
    carried = [0.0] * len(weights)
    for i in range(len(weights) - 1, -1, -1):
        total = weights[i] + carried[i]
        for j, share in rests_on[i].items():
            assert j < i, "a box rests on a box placed after it"
            carried[j] += total * share
    return carried


def _check_loads(
    where: str, rests_on: Sequence[dict[int, float]], weights: Sequence[float], limits: Sequence[float | None]
) -> None:
    for j, (load, limit) in enumerate(zip(loads(rests_on, weights), limits, strict=True)):
        if limit is not None and load > limit + TOLERANCE_KG:
            raise ReplayError(f"{where}: placement #{j} carries {load} kg, over its max_load {limit} kg")


def packed_volume(grids: list[np.ndarray]) -> int:
    return int(sum(int(g.sum()) for g in grids))
