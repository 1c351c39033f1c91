"""Brute-force oracle: every feasible placement of a box, and the reference choice of each policy.

tests/checker.py answers "is this one placement legal?"; the property tests also need "is there
ANY legal placement?" and "which one should the policy have picked?". This module answers those
from the written rules (service/engine's docstring, the policies' docstrings), vectorised with
numpy and sharing no code with service/engine:

- heightmaps are rebuilt here from the placements (placing sets the footprint to z + dz), and
  the tests compare them with the engine's and with the checker's voxel columns;
- orientations come from the box's sides and `vertical`, in the documented order (up = height,
  then width, then length; for each, the other two sides in (length, width, height) order, then
  swapped; duplicates dropped);
- feasibility is evaluated for every anchor at once with sliding windows (max under the footprint
  = the resting level; corner or full support; z + dz <= H);
- the stability score S uses the same operation order as the documented formula, so that equal
  scores are equal floats here and in the engine and tie-breaks can be compared exactly;
- the WallE search space is a set of (c, x, y) points kept by the rule in kernels.update_points'
  docstring (the test of update_points checks that rule on hand cases; here it is re-derived);
- the weight rules (payload, load bearing) filter the anchors for the box being decided (`weight`):
  the share matrix A (A[i, j]: the share of box i's bottom contact on box j) gives every load at once,
  weights @ A @ (I - A)^-1, and what a new box adds, w * s @ (I - A)^-1 for its contact shares s
  (the engine sweeps placement indices instead; the checker recomputes loads from its voxels).

Units: grid cells. Arrays are indexed [x, y] like the engine's heightmaps.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

SIDES = ("length", "width", "height")
Extent = tuple[int, int, int]
"""(dx, dy, dz) of one orientation."""


def orientations(length: int, width: int, height: int, vertical: Iterable[str]) -> list[Extent]:
    """Distinct allowed extents in the documented order (up = height, width, length)."""
    sides = {"length": length, "width": width, "height": height}
    allowed = set(vertical)
    out: list[Extent] = []
    for up in ("height", "width", "length"):
        if up not in allowed:
            continue
        a, b = (s for s in SIDES if s != up)
        for along_x, along_y in ((a, b), (b, a)):
            extent = (sides[along_x], sides[along_y], sides[up])
            if extent not in out:
                out.append(extent)
    return out


@dataclass(frozen=True)
class Candidate:
    """One feasible placement: container c, anchor (x, y), resting level z, orientation index o
    (into the box's fitting orientations), extent, and the stability score S (nan if not asked)."""

    c: int
    x: int
    y: int
    z: int
    o: int
    extent: Extent
    score: float

    @property
    def where(self) -> tuple[int, int, int, int, int, int, int]:
        """(c, x, y, z, dx, dy, dz): what a Placement must match."""
        return (self.c, self.x, self.y, self.z, *self.extent)


class Oracle:
    """The shipment, tracked independently: one int64 (L, W) column-height map per opened container."""

    def __init__(
        self, container: tuple[int, int, int], max_containers: int, support: str, max_weight: float | None = None
    ):
        self.length, self.width, self.height = container
        self.max_containers = max_containers
        self.support = support
        self.cols: list[np.ndarray] = []
        self.points: set[tuple[int, int, int]] = set()
        """The WallE search space (c, x, y)."""
        self.max_weight = np.inf if max_weight is None else max_weight
        self.weight = 0.0
        """kg of the box being decided: anchors that would break a weight rule are infeasible."""
        self.owner_cols: list[np.ndarray] = []
        """Per container: which placement's top each column is (-1: the floor)."""
        self.rests: list[dict[int, float]] = []
        self.weights: list[float] = []
        self.limits: list[float] = []
        self.held: list[float] = []
        self.sides: set[int] = set()
        """Every side length of the boxes placed so far."""
        self.kinds: set[tuple[int, ...]] = set()
        """The distinct boxes placed so far, by their sorted sides."""

    @property
    def repetition(self) -> float:
        """1 - distinct boxes / boxes placed (0 with nothing placed)."""
        return 1.0 - len(self.kinds) / len(self.rests) if self.rests else 0.0

    def _spread(self) -> tuple[np.ndarray, np.ndarray]:
        """((I - A)^-1, spare capacity per placed box)."""
        n = len(self.weights)
        a = np.zeros((n, n))
        for i, rest in enumerate(self.rests):
            for j, share in rest.items():
                a[i, j] = share
        through = np.linalg.inv(np.eye(n) - a)
        load = np.asarray(self.weights) @ a @ through
        return through, np.asarray(self.limits) - load

    def admissible_mask(self, c: int, extent: Extent, z: np.ndarray) -> np.ndarray:
        """Which anchors of `z` (levels, -1 infeasible) keep the weight rules for a box of self.weight kg."""
        ok = z >= 0
        if self.weight <= 0.0 or not ok.any():
            return ok
        held = self.held[c] if c < self.n_open else 0.0
        if held + self.weight > self.max_weight + 1e-6:
            return np.zeros_like(ok)
        if c >= self.n_open or not self.weights:
            return ok
        dx, dy, _ = extent
        through, spare = self._spread()
        cols, owners = self.cols[c], self.owner_cols[c]
        for x, y in zip(*np.nonzero(ok), strict=True):
            level = int(z[x, y])
            if level == 0:
                continue
            foot = (slice(x, x + dx), slice(y, y + dy))
            touching = owners[foot][(cols[foot] == level) & (owners[foot] >= 0)]
            if touching.size == 0:
                continue
            s = np.bincount(touching, minlength=len(self.weights)) / touching.size
            if (self.weight * (s @ through) > spare + 1e-6).any():
                ok[x, y] = False
        return ok

    @property
    def n_open(self) -> int:
        return len(self.cols)

    def fits_empty(self, extent: Extent) -> bool:
        dx, dy, dz = extent
        return dx <= self.length and dy <= self.width and dz <= self.height

    def map_of(self, c: int) -> np.ndarray:
        """Container c's column heights; an all-zero map for the next, not yet opened container."""
        if c < self.n_open:
            return self.cols[c]
        return np.zeros((self.length, self.width), dtype=np.int64)

    # -- the rule, for every anchor at once ---------------------------------------------------------

    def levels(self, c: int, extent: Extent) -> np.ndarray:
        """Resting level at every anchor, int64 (L-dx+1, W-dy+1); -1 where infeasible."""
        dx, dy, dz = extent
        cols = self.map_of(c)
        if dx > self.length or dy > self.width:
            return np.full((0, 0), -1, dtype=np.int64)
        windows = sliding_window_view(cols, (dx, dy))
        z = windows.max(axis=(2, 3))
        ok = z + dz <= self.height
        if self.support == "corners":
            nx, ny = z.shape
            for corner in (cols[:nx, :ny], cols[dx - 1 :, :ny], cols[:nx, dy - 1 :], cols[dx - 1 :, dy - 1 :]):
                ok &= corner == z
        elif self.support == "full":
            ok &= windows.min(axis=(2, 3)) == z
        elif self.support != "none":
            raise ValueError(self.support)
        z = np.where(ok, z, -1)
        return np.where(self.admissible_mask(c, extent, z), z, -1)

    def rest(self, c: int, x: int, y: int, extent: Extent) -> int:
        """Resting level of one anchor, -1 if infeasible (outside, too tall or unsupported)."""
        dx, dy, _ = extent
        if x < 0 or y < 0 or x + dx > self.length or y + dy > self.width:
            return -1
        return int(self.levels(c, extent)[x, y])

    def scores(self, c: int, extent: Extent, z: np.ndarray, alphas: Sequence[float]) -> np.ndarray:
        """The policy's score at every anchor: the seed's S for five alphas, else the weighted sum of
        the scale-free features (feature_values) for one weight per feature."""
        if len(alphas) == 5:
            return self.seed_scores(c, extent, z, alphas)
        out = np.zeros(z.shape, dtype=np.float64)
        for x in range(z.shape[0]):
            for y in range(z.shape[1]):
                if z[x, y] >= 0:
                    s = 0.0
                    for w, f in zip(alphas, self.feature_values(c, x, y, int(z[x, y]), extent), strict=True):
                        s += float(w) * f
                    out[x, y] = s
        return out

    def feature_values(self, c: int, x: int, y: int, z: int, extent: Extent) -> list[float]:
        """The fourteen scale-free terms of a placement resting at z, written from their definitions:
        g_var, g_high, g_flush over the ring of cells sharing an edge with the footprint inside the
        container (per ring cell; g_var also per H); (c*L + x + y)/(L + W); z/H; top/H; x/L; y/W;
        trapped void / (dx*dy*H); side area touching a wall or a higher column / side area;
        footprint cells at z / footprint; dz/H; how far the box stands on end, (dz - shortest side) /
        (longest - shortest side); dy/(dx + dy)."""
        dx, dy, dz = extent
        cols = self.map_of(c)
        length, width, height = self.length, self.width, self.height
        top = z + dz
        ring: list[int] = []
        side_contact = 0
        for i, j, on_grid, run in (
            (x - 1, None, x >= 1, dy), (x + dx, None, x + dx < length, dy),
            (None, y - 1, y >= 1, dx), (None, y + dy, y + dy < width, dx),
        ):
            if not on_grid:
                side_contact += run * dz  # a wall
                continue
            cells = [int(cols[i, jj]) for jj in range(y, y + dy)] if j is None else [
                int(cols[ii, j]) for ii in range(x, x + dx)]
            ring += cells
            side_contact += sum(min(h, top) - z for h in cells if h > z)
        footprint = cols[x : x + dx, y : y + dy]
        n = len(ring)
        g_var = sum(abs(h - top) for h in ring)
        return [
            g_var / (n * height) if n else 0.0,
            sum(h > top for h in ring) / n if n else 0.0,
            sum(h == top for h in ring) / n if n else 0.0,
            (c * length + x + y) / (length + width),
            z / height,
            top / height,
            x / length,
            y / width,
            (dx * dy * z - int(footprint.sum())) / (dx * dy * height),
            side_contact / (2 * (dx + dy) * dz),
            int((footprint == z).sum()) / (dx * dy),
            dz / height,
            (dz - min(extent)) / (max(extent) - min(extent)) if max(extent) > min(extent) else 0.0,
            dy / (dx + dy),
        ]

    def seed_scores(self, c: int, extent: Extent, z: np.ndarray, alphas: Sequence[float]) -> np.ndarray:
        """S at every anchor (same shape as z) for a box resting at z: the ring is the cells sharing
        an edge with the footprint inside the container, compared with the top z + dz."""
        dx, dy, dz = extent
        cols = self.map_of(c)
        nx, ny = z.shape
        top = (z + dz)[:, :, None]
        g_var = np.zeros((nx, ny), dtype=np.int64)
        g_high = np.zeros((nx, ny), dtype=np.int64)
        g_flush = np.zeros((nx, ny), dtype=np.int64)
        along_y = sliding_window_view(cols, dy, axis=1)  # (L, W-dy+1, dy): cells (i, y..y+dy-1)
        along_x = sliding_window_view(cols, dx, axis=0)  # (L-dx+1, W, dx): cells (x..x+dx-1, j)
        xs = np.arange(nx)[:, None]
        ys = np.arange(ny)[None, :]
        strips = [
            (along_y[np.clip(xs - 1, 0, None), ys], xs >= 1),  # the column left of the footprint
            (along_y[np.clip(xs + dx, None, self.length - 1), ys], xs + dx < self.length),  # right
            (along_x[xs, np.clip(ys - 1, 0, None)], ys >= 1),  # in front
            (along_x[xs, np.clip(ys + dy, None, self.width - 1)], ys + dy < self.width),  # behind
        ]
        for cells, inside in strips:
            mask = np.broadcast_to(inside, (nx, ny))[:, :, None]
            g_var += np.where(mask, np.abs(cells - top), 0).sum(axis=2)
            g_high += np.where(mask, cells > top, False).sum(axis=2)
            g_flush += np.where(mask, cells == top, False).sum(axis=2)
        ij = c * self.length + xs + ys
        a1, a2, a3, a4, a5 = (float(a) for a in alphas)
        return -a1 * g_var + a2 * g_high + a3 * g_flush - a4 * ij - a5 * z

    def candidates(
        self, extents: Sequence[Extent], containers: Iterable[int], alphas: Sequence[float] | None = None
    ) -> list[Candidate]:
        """Every feasible (container, anchor, orientation) in the given containers."""
        out: list[Candidate] = []
        for c in containers:
            for o, extent in enumerate(extents):
                z = self.levels(c, extent)
                if z.size == 0:
                    continue
                s = self.scores(c, extent, z, alphas) if alphas is not None else np.full(z.shape, np.nan)
                for x, y in zip(*np.nonzero(z >= 0), strict=True):
                    out.append(Candidate(c, int(x), int(y), int(z[x, y]), o, extent, float(s[x, y])))
        return out

    def point_candidates(
        self, extents: Sequence[Extent], points: Iterable[tuple[int, int, int]], alphas: Sequence[float]
    ) -> list[Candidate]:
        """The seed's search space: every point and orientation at the anchors (px + sx*dx, py + sy*dy),
        sx, sy in {-1, 0, 1}; distinct (c, x, y, o) only."""
        found: dict[tuple[int, int, int, int], Candidate] = {}
        maps: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}
        for c, px, py in points:
            for o, extent in enumerate(extents):
                dx, dy, _ = extent
                if (c, o) not in maps:
                    levels = self.levels(c, extent)
                    maps[c, o] = levels, self.scores(c, extent, np.maximum(levels, 0), alphas)
                z_map, s_map = maps[c, o]
                if z_map.size == 0:
                    continue
                for sx in (-1, 0, 1):
                    for sy in (-1, 0, 1):
                        x, y = px + sx * dx, py + sy * dy
                        if not (0 <= x < z_map.shape[0] and 0 <= y < z_map.shape[1]) or z_map[x, y] < 0:
                            continue
                        found[(c, x, y, o)] = Candidate(c, x, y, int(z_map[x, y]), o, extent, float(s_map[x, y]))
        return list(found.values())

    # -- changing -----------------------------------------------------------------------------------

    def apply(
        self, c: int, x: int, y: int, z: int, dx: int, dy: int, dz: int, weight: float = 0.0,
        max_load: float | None = None,
    ) -> None:
        """Record a placement: open container c if it is the next one, raise its footprint to z + dz,
        and update the search space (points strictly under the box go, except its own corner;
        its four corners come in where inside the container, far walls included)."""
        if c == self.n_open:
            self.cols.append(np.zeros((self.length, self.width), dtype=np.int64))
            self.owner_cols.append(np.full((self.length, self.width), -1, dtype=np.int64))
            self.held.append(0.0)
            self.points.add((c, 0, 0))
        foot = (slice(x, x + dx), slice(y, y + dy))
        touching = self.owner_cols[c][foot][(self.cols[c][foot] == z) & (self.owner_cols[c][foot] >= 0)]
        owners, counts = np.unique(touching, return_counts=True) if z > 0 else (touching[:0], touching[:0])
        self.rests.append({int(o): int(n) / int(counts.sum()) for o, n in zip(owners, counts, strict=True)})
        self.weights.append(weight)
        self.limits.append(np.inf if max_load is None else max_load)
        self.held[c] += weight
        self.owner_cols[c][foot] = len(self.weights) - 1
        self.cols[c][x : x + dx, y : y + dy] = z + dz
        self.sides.update((dx, dy, dz))
        self.kinds.add(tuple(sorted((dx, dy, dz))))
        self.points = {
            (pc, px, py)
            for pc, px, py in self.points
            if not (pc == c and x <= px < x + dx and y <= py < y + dy and (px, py) != (x, y))
        }
        for qx, qy in ((x, y), (x + dx, y), (x, y + dy), (x + dx, y + dy)):
            if qx <= self.length and qy <= self.width:
                self.points.add((c, qx, qy))


# -- the policies' reference choices ------------------------------------------------------------------


def longest_row(sides: set[int], gap: int) -> int:
    """The longest total <= gap of the sides, each used any number of times (the totals reachable from 0
    by adding a side, collected as a set)."""
    reachable = {0}
    for v in range(1, gap + 1):
        if any(v - s in reachable for s in sides):
            reachable.add(v)
    return max(reachable)

SortKey = Callable[[Candidate], tuple[float, ...]]
"""Orders candidates best first: the policy picks the minimum."""


def first_fit_key(k: Candidate) -> tuple[int, ...]:
    """First fit: orientation outermost, then container, then row-major (y outer, x inner)."""
    return (k.o, k.c, k.y, k.x)


def floor_key(k: Candidate) -> tuple[int, ...]:
    """Floor building: lowest z; ties to the earlier container, row-major scan order, orientation."""
    return (k.z, k.c, k.y, k.x, k.o)


def column_key(k: Candidate) -> tuple[int, ...]:
    """Column building: highest z; same tie-breaks as floor building."""
    return (-k.z, k.c, k.y, k.x, k.o)


def walle_key(in_order: bool) -> SortKey:
    """WallE: highest S, ties to (c, x, y, o); with in_order the container comes first."""

    def key(k: Candidate) -> tuple[float, ...]:
        if in_order:
            return (k.c, -k.score, k.x, k.y, k.o)
        return (-k.score, k.c, k.x, k.y, k.o)

    return key


def dbl_key(k: Candidate) -> tuple[int, ...]:
    """Deepest-bottom-left: containers in order, then the lowest z, x, y, orientation."""
    return (k.c, k.z, k.x, k.y, k.o)


def hm_key(oracle: Oracle) -> SortKey:
    """Heightmap minimisation: containers in order, then the least increase of the top view's sum."""

    def key(k: Candidate) -> tuple[int, ...]:
        dx, dy, dz = k.extent
        below = int(oracle.map_of(k.c)[k.x : k.x + dx, k.y : k.y + dy].sum())
        return (k.c, dx * dy * (k.z + dz) - below, k.z, k.x, k.y, k.o)

    return key
