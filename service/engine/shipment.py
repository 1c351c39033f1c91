"""Shipment state: the open containers' heightmaps and the WallE search space.

The state is what the service rebuilds by replaying its placement log, and what training
environments step. It never chooses anything: policies do (service/policies/).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from functools import lru_cache

import numpy as np

from . import kernels
from .world import Box, ContainerSpec, InvalidInput, Placement, Support

WEIGHTLESS = Box(1, 1, 1)
"""What `check` and `place` assume when no box is given: 0 kg, unlimited max_load."""

UNFIT_MEMO = 20_000
"""Entries of the per-container misfit memo (ShipmentState.unfit_skip) before it is cleared."""
SEARCH_POINTS = 0
"""unfit_skip's `search`: the seed's points (kernels.rank_points)."""
SEARCH_CELLS = 1
"""unfit_skip's `search`: every cell (kernels.rank_cells); a container with no feasible cell has no
feasible point either."""

_CONTENT_IDS = itertools.count(1)
"""Source of ShipmentState.contents: one id per container content ever made, in any state (0: empty)."""


class _Bearing:
    """Load-bearing bookkeeping, kept from the first placed box with a max_load on (before it, nothing
    could overload anything: loads only go down, onto boxes placed earlier).

    owners: int32 like heights: the index (into placements) of the box whose top each cell is, -1 floor.
    sup_ptr / sup_idx / sup_frac: CSR rows by placement index, the boxes each one rests on and the share
        of its contact cells on each (summing to 1; empty on the floor and for boxes placed before the
        bookkeeping started, whose supports carry no limit).
    spare: kg each placed box may still carry (max_load - load; inf when unlimited).
    delta: zero scratch for kernels.admissible, one float per placement.
    """

    def __init__(self, n_rows: int, length: int, width: int):
        self.owners = np.full((n_rows, length, width), -1, dtype=np.int32)
        self.sup_ptr = np.zeros(17, dtype=np.int64)
        self.sup_idx = np.zeros(16, dtype=np.int64)
        self.sup_frac = np.zeros(16, dtype=np.float64)
        self.spare = np.zeros(16, dtype=np.float64)
        self.delta = np.zeros(16, dtype=np.float64)
        self.n = 0

    def copy(self) -> _Bearing:
        other = _Bearing.__new__(_Bearing)
        other.owners = self.owners.copy()
        other.sup_ptr = self.sup_ptr.copy()
        other.sup_idx = self.sup_idx.copy()
        other.sup_frac = self.sup_frac.copy()
        other.spare = self.spare.copy()
        other.delta = self.delta.copy()  # all zero, but a roll-out in another thread must not share it
        other.n = self.n
        return other

    def grow_rows(self, n_rows: int) -> None:
        if self.owners.shape[0] < n_rows:
            grown = np.full((n_rows, *self.owners.shape[1:]), -1, dtype=np.int32)
            grown[: self.owners.shape[0]] = self.owners
            self.owners = grown

    def _next(self) -> int:
        n = self.n
        if n + 1 >= self.spare.shape[0]:
            size = 2 * self.spare.shape[0]
            self.spare = np.resize(self.spare, size)
            self.delta = np.zeros(size, dtype=np.float64)
            self.sup_ptr = np.resize(self.sup_ptr, size + 1)
        return n

    def cover(self, p: Placement) -> None:
        """Record a placement made before the bookkeeping started: unlimited, no supports (see the class)."""
        n = self._next()
        self.sup_ptr[n + 1] = self.sup_ptr[n]
        self.spare[n] = math.inf
        self.owners[p.container][p.x : p.x + p.dx, p.y : p.y + p.dy] = n
        self.n = n + 1

    def add(self, p: Placement, capacity: float, hm: np.ndarray) -> None:
        """Record placement number self.n (resting on `hm`, the heightmap before it) and cover its footprint."""
        n = self._next()
        start = int(self.sup_ptr[n])
        foot = (slice(p.x, p.x + p.dx), slice(p.y, p.y + p.dy))
        below = self.owners[p.container][foot]
        touching = below[(hm[foot] == p.z) & (below >= 0)] if p.z > 0 else below[:0]
        idx, counts = np.unique(touching, return_counts=True)
        end = start + len(idx)
        if end > self.sup_idx.shape[0]:
            size = max(end, 2 * self.sup_idx.shape[0])
            self.sup_idx = np.resize(self.sup_idx, size)
            self.sup_frac = np.resize(self.sup_frac, size)
        self.sup_idx[start:end] = idx
        self.sup_frac[start:end] = counts / counts.sum() if len(idx) else counts
        self.sup_ptr[n + 1] = end
        self.spare[n] = capacity
        self.owners[p.container][foot] = n
        self.n = n + 1


class ShipmentState:
    """Containers of one type, opened in order, at most `max_containers`.

    heights: int32 (capacity, L, W); rows 0..n_open-1 are the open containers' top views, and row
        n_open (when below max_containers) is an all-zero container ready to be opened.
    points: int32 (capacity, 3) rows (c, x, y): the WallE search space, first n_points rows valid,
        grouped by ascending container.
    Weights (kg): `weight[c]` is what container c holds, `moment[c]` the sum of weight x box centre
        (x, y, z, cells) for its centre of gravity, `room[c]` its payload minus its weight (inf without
        a payload). Load bearing is tracked from the first box with a max_load (_Bearing).
    Container types (`types`, several): each container has its own type, `kinds[c]` (an index into
        `types`), chosen when it opens (new_type). The arrays are padded to the largest length and
        width of the types, `container` then being that frame (no payload, no cost): container c uses
        heights[c, :L, :W] of its own type's L x W, and the kernels search each container on a copy of
        exactly that (base.py). With one type everything is as it always was.
    """

    def __init__(
        self,
        container: ContainerSpec,
        max_containers: int = 16,
        support: Support | str = Support.CORNERS,
        types: Sequence[ContainerSpec] = (),
        sequence: Sequence[int] = (),
    ):
        if isinstance(max_containers, bool) or not isinstance(max_containers, int) or max_containers < 1:
            raise InvalidInput(f"max_containers must be an integer >= 1, got {max_containers!r}")
        self.types: tuple[ContainerSpec, ...] = tuple(types) if types else (container,)
        if len(self.types) > 1:
            container = ContainerSpec.frame(self.types)
        if any(not 0 <= t < len(self.types) for t in sequence):
            raise InvalidInput(f"the container sequence names types 0..{len(self.types) - 1} only, got {sequence!r}")
        self.sequence: tuple[int, ...] = tuple(sequence)
        """Declared types of the first containers, in order; after it, new_type's rule."""
        self.prefer: int | None = None
        """A type new containers take where it holds the box, instead of the cheapest (planners' trials)."""
        self.kinds: list[int] = []
        self.container = container
        self.max_containers = max_containers
        self.support = Support.parse(support)
        self.n_open = 0
        # one row per open container plus an empty one for the next; grown on demand
        self.heights = np.zeros((min(max_containers, 2), container.length, container.width), dtype=np.int32)
        self.points = np.zeros((16, 3), dtype=np.int32)
        self.n_points = 0
        self.placements: list[Placement] = []
        self.boxes: list[Box | None] = []
        """The box of each placement, in order, as `place` was given it (None where it was given none: a
        weightless box of unknown kind; what a policy may forecast the rest of the flow from)."""
        self.box_counts: dict[Box, int] = {}
        """How many of `boxes` are of each kind (equal Box values), in the order the kinds first came; the
        boxes of unknown kind are not counted."""
        self.packed_volume = np.zeros(max_containers, dtype=np.int64)
        self.weight = np.zeros(max_containers, dtype=np.float64)
        self.moment = np.zeros((max_containers, 3), dtype=np.float64)
        self.room = np.full(max_containers, self.types[0].payload, dtype=np.float64)
        self._bearing: _Bearing | None = None
        # Orientation-extent sets (as bytes) known to fit no open container. A cache, not state:
        # valid until the next placement, which clears it. Repeated misfits of one box type (BR's
        # skip-and-continue protocol, repeated 422s) then skip the full every-cell search.
        self._unfit_open: set[bytes] = set()
        self.contents = np.zeros(max_containers, dtype=np.int64)
        """An id of each container's content: 0 while empty, a new one (_CONTENT_IDS) at each placement
        into it, so equal ids mean equal contents in this state and every copy of it."""
        # (content id, unfit_skip key) of the containers a search found no feasible anchor in, for those
        # extents, weight, search and support rule. Shared with every copy (the ids are unique to each
        # content, so one copy's entries hold for another): a look-ahead's roll-outs and a buffer's
        # picks rank the same boxes again and again, and a container that did not change is then skipped
        # at once (most of a 16-container search's points lie in containers full for the box).
        self._unfit_in: dict[tuple[int, bytes], None] = {}
        self._sides: set[int] = set()
        """Every side length (cells) of the boxes placed so far: what rows of later boxes may be made of."""
        self._sides_key: tuple[int, ...] = ()
        self._box_kinds: set[tuple[int, int, int]] = set()
        """The distinct boxes placed so far, by their sorted sides."""

    def copy(self) -> ShipmentState:
        """An independent copy: placing into it never changes this state (look-ahead roll-outs).

        The heightmaps, search points and volumes are copied arrays; the placements list is a new
        list of the same (immutable) Placement values.
        """
        other = ShipmentState.__new__(ShipmentState)
        other.types = self.types
        other.sequence = self.sequence
        other.prefer = self.prefer
        other.kinds = list(self.kinds)
        other.container = self.container
        other.max_containers = self.max_containers
        other.support = self.support
        other.n_open = self.n_open
        other.heights = self.heights.copy()
        other.points = self.points.copy()
        other.n_points = self.n_points
        other.placements = list(self.placements)
        other.boxes = list(self.boxes)
        other.box_counts = dict(self.box_counts)
        other.packed_volume = self.packed_volume.copy()
        other.weight = self.weight.copy()
        other.moment = self.moment.copy()
        other.room = self.room.copy()
        other._bearing = None if self._bearing is None else self._bearing.copy()
        other._unfit_open = set(self._unfit_open)
        other.contents = self.contents.copy()
        other._unfit_in = self._unfit_in  # shared on purpose (see __init__)
        other._sides = set(self._sides)
        other._sides_key = self._sides_key
        other._box_kinds = set(self._box_kinds)
        return other

    # -- reading -----------------------------------------------------------------------------------

    @property
    def can_open(self) -> bool:
        """Whether another container may still be opened."""
        return self.n_open < self.max_containers

    @property
    def containers_used(self) -> int:
        return self.n_open

    @property
    def boxes_placed(self) -> int:
        return len(self.placements)

    @property
    def fill(self) -> float:
        """Packed box volume / (containers used x container volume); 0 with no container open."""
        if self.n_open == 0:
            return 0.0
        if self.uniform:
            return float(self.packed_volume[: self.n_open].sum()) / (self.n_open * self.container.volume)
        return float(self.packed_volume[: self.n_open].sum()) / sum(self.types[k].volume for k in self.kinds)

    @property
    def uniform(self) -> bool:
        """One container type (the state as it always was)."""
        return len(self.types) == 1

    @property
    def cost(self) -> float:
        """What the open containers cost, by their types."""
        return float(sum(self.types[k].cost for k in self.kinds))

    def spec_of(self, c: int) -> ContainerSpec:
        """Container c's type (an open one)."""
        return self.types[self.kinds[c]] if not self.uniform else self.container

    def new_type(self, box: Box) -> int | None:
        """The type the next container takes for `box`, None when none may: the declared sequence's entry
        (if it holds the box), else `prefer` where it holds the box, else the cheapest type that holds
        it (ties: the larger volume, then the earlier listed)."""
        if self.uniform:
            return 0
        n = self.n_open
        if n < len(self.sequence):
            t = self.sequence[n]
            return t if self.types[t].holds(box) else None
        if self.prefer is not None and self.types[self.prefer].holds(box):
            return self.prefer
        holding = [t for t, spec in enumerate(self.types) if spec.holds(box)]
        if not holding:
            return None
        return min(holding, key=lambda t: (self.types[t].cost, -self.types[t].volume, t))

    def spec_for(self, c: int, box: Box = WEIGHTLESS) -> ContainerSpec:
        """Container c's type: an open one's (spec_of), or for c == n_open the type the next container takes
        for `box` (InvalidInput when none holds it)."""
        if c > self.n_open or c < 0:
            raise ValueError(f"container {c} is neither open nor the next one ({self.n_open} open)")
        if c < self.n_open:
            return self.spec_of(c)
        t = self.new_type(box)
        if t is None:
            raise InvalidInput(f"no container type holds {box}")
        return self.types[t]

    def alone(self, c: int, box: Box = WEIGHTLESS) -> ShipmentState:
        """Container c as a shipment of its own: one container of its type, under the same support rule,
        holding c's placements (replayed in their order, as container 0). c == n_open: an empty one of the
        type the next container takes for `box` (none open). What a policy asks "what could this
        container still take?" of, without the other containers."""
        one = ShipmentState(self.spec_for(c, box), 1, self.support)
        for p, placed in zip(self.placements, self.boxes, strict=True):
            if p.container == c:
                one.place(Placement(0, p.x, p.y, p.z, p.dx, p.dy, p.dz, p.orientation, p.score),
                          WEIGHTLESS if placed is None else placed)
        return one

    def stack_of(self, c: int, spec: ContainerSpec) -> np.ndarray:
        """Container c's heights at its type's size, (1, L, W), a contiguous copy (zeros for the next one)."""
        if c < self.n_open:
            return np.ascontiguousarray(self.heights[c : c + 1, : spec.length, : spec.width])
        return np.zeros((1, spec.length, spec.width), dtype=np.int32)

    def limits_of(self, box: Box, c: int, spec: ContainerSpec) -> tuple:
        """`limits(box)` for container c alone, at its type's size (it is index 0 of stack_of)."""
        room = self.room[c : c + 1].copy() if c < self.n_open else np.array([spec.payload], dtype=np.float64)
        lim = self.limits(box)
        if not lim[2] or c >= self.n_open:
            return (lim[0], room, False, *lim[3:])
        owners = np.ascontiguousarray(lim[3][c : c + 1, : spec.length, : spec.width])
        return (lim[0], room, True, owners, *lim[4:])

    def open_heights(self) -> np.ndarray:
        """heights[:n_open], the open containers' top views."""
        return self.heights[: self.n_open]

    def fitting_extents(self, box: Box) -> tuple[np.ndarray, np.ndarray]:
        """Orientations of `box` that fit this container type (InvalidInput if none); with several types,
        those that fit some type (InvalidInput when no type holds the box)."""
        if self.uniform:
            return box.fitting_extents(self.container)
        found: set[int] = set()
        refusals = []
        for spec in self.types:
            try:
                found.update(int(i) for i in box.fitting_extents(spec)[1])
            except InvalidInput as exc:
                refusals.append(str(exc))
        if not found:
            raise InvalidInput(f"no container type holds the box: {'; '.join(refusals)}")
        idx = np.array(sorted(found), dtype=np.int64)
        return np.ascontiguousarray(box.extents[idx]), idx

    def known_unfit(self, ext: np.ndarray, weight: float = 0.0) -> bool:
        """Whether a full search already found no open container that takes any of these extents (for a
        box of this weight: a heavier one is refused where a lighter one fits)."""
        return _unfit_key(ext, weight) in self._unfit_open

    def note_unfit(self, ext: np.ndarray, weight: float = 0.0) -> None:
        """Record that a full search of every open container found no feasible anchor for `ext`."""
        self._unfit_open.add(_unfit_key(ext, weight))

    def unfit_skip(self, ext: np.ndarray, weight: float, search: int) -> tuple[np.ndarray, bytes]:
        """(skip, key) for kernels.rank_points / rank_cells: skip[c] = 1 for each open container an earlier
        search (`search`: SEARCH_POINTS or SEARCH_CELLS) of these extents, at this weight and support
        rule, found no feasible anchor in, while its content has not changed since (a cache, exact: a
        container's candidates depend on its own top view, load and bearing alone). Pass the search's
        `seen` and `key` to note_seen afterwards."""
        key = _unfit_key(ext, weight) + bytes((search, int(self.support)))
        memo = self._unfit_in
        if not memo:
            return np.zeros(self.heights.shape[0], dtype=np.uint8), key
        known = [1 if (content, key) in memo else 0 for content in self.contents[: self.n_open].tolist()]
        known += [0] * (self.heights.shape[0] - len(known))
        return np.array(known, dtype=np.uint8), key

    def note_seen(self, seen: np.ndarray, key: bytes) -> None:
        """Record the containers a search marked kernels.SEEN_EMPTY (unfit_skip's other half); a
        search of every cell counts for the points too."""
        marks = seen[: self.n_open].tobytes()
        if kernels.SEEN_EMPTY not in marks:
            return
        memo = self._unfit_in
        if len(memo) > UNFIT_MEMO:
            memo.clear()
        keys = [key]
        if key[-2] == SEARCH_CELLS:
            keys.append(key[:-2] + bytes((SEARCH_POINTS, key[-1])))
        contents = self.contents
        for c, mark in enumerate(marks):
            if mark == kernels.SEEN_EMPTY:
                for k in keys:
                    memo[(int(contents[c]), k)] = None

    @property
    def bearing(self) -> bool:
        """Whether load bearing is tracked (some placed box has a max_load)."""
        return self._bearing is not None

    @property
    def bearing_nbytes(self) -> int:
        """Bytes of the load-bearing bookkeeping (0 until it starts), for the service's cache budget."""
        b = self._bearing
        if b is None:
            return 0
        arrays = (b.owners, b.sup_ptr, b.sup_idx, b.sup_frac, b.spare, b.delta)
        return int(sum(a.nbytes for a in arrays))

    def limits(self, box: Box) -> tuple:
        """The weight rules' input to the kernels for `box` (kernels.admissible's `limits`)."""
        b = self._bearing
        if b is None or box.weight <= 0.0:
            if box.weight <= 0.0:
                return kernels.unlimited(self.room)
            return (box.weight, *kernels.unlimited(self.room)[1:])
        return (box.weight, self.room, True, b.owners, b.sup_ptr, b.sup_idx, b.sup_frac, b.spare, b.delta)

    def centre_of_gravity(self, c: int) -> tuple[float, float, float] | None:
        """Container c's centre of gravity (x, y, z in cells from its origin corner); None when it holds
        no weight."""
        w = float(self.weight[c])
        if w <= 0.0:
            return None
        mx, my, mz = (float(v) / w for v in self.moment[c])
        return (mx, my, mz)

    # -- the rule ----------------------------------------------------------------------------------

    def check(self, p: Placement, box: Box = WEIGHTLESS, kind: int | None = None) -> str | None:
        """Why `p` (of `box`, for its weight) is infeasible in the current state, or None when it is feasible.

        `kind`: the type of the container `p` opens (several types; default new_type(box))."""
        spec = self.container
        for name in ("container", "x", "y", "z", "dx", "dy", "dz"):
            value = getattr(p, name)
            # bool is an int subclass, and a float would be truncated silently by the kernels
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                return f"{name} must be an integer number of grid cells, got {value!r}"
        if not 0 <= p.container < self.max_containers:
            return f"container {p.container} is outside 0..{self.max_containers - 1}"
        if p.container > self.n_open:
            return f"container {p.container} cannot be opened before container {self.n_open}"
        if min(p.dx, p.dy, p.dz) < 1:
            return "extent must be >= 1 on every axis"
        at = p.container  # the container's index in `limits` (0 in a single container's own limits)
        if self.uniform:
            hm = self._heights_for(p.container)
            limits = self.limits(box)
        else:
            if p.container < self.n_open:
                spec = self.spec_of(p.container)
            else:
                t = self.new_type(box) if kind is None else kind
                if t is None or not 0 <= t < len(self.types):
                    return "no container type may be opened for this box"
                spec = self.types[t]
            hm = self.stack_of(p.container, spec)[0]
            limits = self.limits_of(box, p.container, spec)
            at = 0
        if p.x < 0 or p.y < 0 or p.x + p.dx > spec.length or p.y + p.dy > spec.width:
            return "footprint is not inside the container"
        z = kernels.rest_level(hm, p.x, p.y, p.dx, p.dy, p.dz, spec.height, int(self.support))
        if z < 0:
            top = int(hm[p.x : p.x + p.dx, p.y : p.y + p.dy].max())
            if top + p.dz > spec.height:
                return "box would stick out of the container's top"
            return f"footprint is not supported under the {self.support.label!r} rule"
        if z != p.z:
            return f"box must rest at z={z}, not z={p.z}"
        if box.weight > limits[1][at] + kernels.LOAD_TOLERANCE:
            return (
                f"container {p.container} holds {self.weight[p.container]:g} kg: {box.weight:g} kg more is over "
                f"its payload of {spec.payload:g} kg"
            )
        if not kernels.admissible(limits, at, p.x, p.y, p.dx, p.dy, p.z, hm):
            return f"{box.weight:g} kg there would overload a box below it (max_load)"
        return None

    def reach(self, box: Box) -> np.ndarray:
        """kernels.reach_floor over the sides of every box placed so far and of `box`, up to the largest
        side of any container type: best[v] is the longest row of such sides that fits a gap of v cells
        exactly, so a gap of v leaves v - best[v] cells that no row of boxes seen so far can fill."""
        key = self._sides_key
        if not self._sides.issuperset(box.sides):
            key = tuple(sorted(self._sides.union(box.sides)))
        frame = self.container  # with several types, the box around them all
        return _reach_table(key, max(frame.length, frame.width, frame.height))

    @property
    def repetition(self) -> float:
        """1 - distinct boxes / boxes placed (by sorted sides): 0 while every box so far was new, towards 1
        when a few kinds repeat (how far the boxes seen so far predict the next ones)."""
        n = len(self.placements)
        return 1.0 - len(self._box_kinds) / n if n else 0.0

    def _heights_for(self, c: int) -> np.ndarray:
        if c < self.n_open:
            return self.heights[c]
        return np.zeros((self.container.length, self.container.width), dtype=np.int32)

    # -- changing ----------------------------------------------------------------------------------

    def place(self, p: Placement, box: Box = WEIGHTLESS, kind: int | None = None) -> None:
        """Apply a feasible placement of `box` (opening container n_open if p.container == n_open, of type
        `kind` where given, else new_type(box)).

        Raises InvalidInput, leaving the state unchanged, when the placement breaks a rule.
        """
        reason = self.check(p, box, kind)
        if reason is not None:
            raise InvalidInput(f"infeasible placement {p}: {reason}")
        if p.container == self.n_open:
            t = self.new_type(box) if kind is None else kind
            assert t is not None  # check() said some type opens
            self._open(t)
        spec = self.spec_of(p.container)
        self._grow_points(self.n_points + 4)
        hm = self.heights[p.container]
        if self._bearing is None and box.max_load is not None:
            self._start_bearing()
        if self._bearing is not None:
            if box.weight > 0.0:
                if self.uniform:
                    kernels.carry(self.limits(box), p.container, p.x, p.y, p.dx, p.dy, p.z, hm)
                else:
                    own = self.stack_of(p.container, spec)[0]
                    kernels.carry(self.limits_of(box, p.container, spec), 0, p.x, p.y, p.dx, p.dy, p.z, own)
            self._bearing.add(p, box.capacity, hm)
        if box.weight > 0.0:
            c = p.container
            self.weight[c] += box.weight
            self.room[c] = spec.payload - self.weight[c]
            self.moment[c] += box.weight * np.array((p.x + p.dx / 2, p.y + p.dy / 2, p.z + p.dz / 2))
        kernels.apply_box(hm, p.x, p.y, p.dx, p.dy, p.z + p.dz)
        self.n_points = kernels.update_points(
            self.points,
            self.n_points,
            p.container,
            p.x,
            p.y,
            p.dx,
            p.dy,
            spec.length,
            spec.width,
        )
        self.packed_volume[p.container] += p.volume
        self.contents[p.container] = next(_CONTENT_IDS)
        self.placements.append(p)
        if box is WEIGHTLESS:
            self.boxes.append(None)
        else:
            self.boxes.append(box)
            self.box_counts[box] = self.box_counts.get(box, 0) + 1
        self._unfit_open.clear()
        self._box_kinds.add(_kind(p.dx, p.dy, p.dz))
        sides = self._sides
        if p.dx not in sides or p.dy not in sides or p.dz not in sides:
            sides.update((p.dx, p.dy, p.dz))
            self._sides_key = tuple(sorted(sides))

    def _start_bearing(self) -> None:
        """Begin load-bearing bookkeeping: who tops each cell, from the placements so far (in order)."""
        b = _Bearing(self.heights.shape[0], self.container.length, self.container.width)
        for p in self.placements:
            b.cover(p)
        self._bearing = b

    def _open(self, kind: int = 0) -> None:
        c = self.n_open
        self.kinds.append(kind)
        self.room[c] = self.types[kind].payload
        need = min(c + 2, self.max_containers)  # keep an empty row for the next container
        if self.heights.shape[0] < need:
            new_cap = min(max(need, 2 * self.heights.shape[0]), self.max_containers)
            grown = np.zeros((new_cap, self.container.length, self.container.width), dtype=np.int32)
            grown[: self.heights.shape[0]] = self.heights
            self.heights = grown
            if self._bearing is not None:
                self._bearing.grow_rows(new_cap)
        self.n_open += 1
        self._grow_points(self.n_points + 1)
        self.points[self.n_points] = (c, 0, 0)
        self.n_points += 1

    def _grow_points(self, need: int) -> None:
        if self.points.shape[0] < need:
            grown = np.zeros((max(need, 2 * self.points.shape[0]), 3), dtype=np.int32)
            grown[: self.n_points] = self.points[: self.n_points]
            self.points = grown


def _kind(a: int, b: int, c: int) -> tuple[int, int, int]:
    if a > b:
        a, b = b, a
    if b > c:
        b, c = c, b
    if a > b:
        a, b = b, a
    return (a, b, c)


@lru_cache(maxsize=1024)
def _reach_table(sides: tuple[int, ...], n: int) -> np.ndarray:
    best = kernels.reach_floor(np.asarray(sides, dtype=np.int64), n)
    best.flags.writeable = False
    return best


def _unfit_key(ext: np.ndarray, weight: float) -> bytes:
    key = ext.tobytes()
    return key if weight <= 0.0 else key + np.float64(weight).tobytes()
