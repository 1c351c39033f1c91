"""Shipment state: the open containers' heightmaps and the WallE search space.

The state is what the service rebuilds by replaying its placement log, and what training
environments step. It never chooses anything: policies do (service/policies/).
"""

from __future__ import annotations

import numpy as np

from . import kernels
from .world import Box, ContainerSpec, InvalidInput, Placement, Support


class ShipmentState:
    """Containers of one type, opened in order, at most `max_containers`.

    heights: int32 (capacity, L, W); rows 0..n_open-1 are the open containers' top views, and row
        n_open (when below max_containers) is an all-zero container ready to be opened.
    points: int32 (capacity, 3) rows (c, x, y): the WallE search space, first n_points rows valid,
        grouped by ascending container.
    """

    def __init__(self, container: ContainerSpec, max_containers: int = 16, support: Support | str = Support.CORNERS):
        if isinstance(max_containers, bool) or not isinstance(max_containers, int) or max_containers < 1:
            raise InvalidInput(f"max_containers must be an integer >= 1, got {max_containers!r}")
        self.container = container
        self.max_containers = max_containers
        self.support = Support.parse(support)
        self.n_open = 0
        # one row per open container plus an empty one for the next; grown on demand
        self.heights = np.zeros((min(max_containers, 2), container.length, container.width), dtype=np.int32)
        self.points = np.zeros((16, 3), dtype=np.int32)
        self.n_points = 0
        self.placements: list[Placement] = []
        self.packed_volume = np.zeros(max_containers, dtype=np.int64)
        # Orientation-extent sets (as bytes) known to fit no open container. A cache, not state:
        # valid until the next placement, which clears it. Repeated misfits of one box type (BR's
        # skip-and-continue protocol, repeated 422s) then skip the full every-cell search.
        self._unfit_open: set[bytes] = set()

    def copy(self) -> ShipmentState:
        """An independent copy: placing into it never changes this state (look-ahead roll-outs).

        The heightmaps, search points and volumes are copied arrays; the placements list is a new
        list of the same (immutable) Placement values.
        """
        other = ShipmentState.__new__(ShipmentState)
        other.container = self.container
        other.max_containers = self.max_containers
        other.support = self.support
        other.n_open = self.n_open
        other.heights = self.heights.copy()
        other.points = self.points.copy()
        other.n_points = self.n_points
        other.placements = list(self.placements)
        other.packed_volume = self.packed_volume.copy()
        other._unfit_open = set(self._unfit_open)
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
        return float(self.packed_volume[: self.n_open].sum()) / (self.n_open * self.container.volume)

    def open_heights(self) -> np.ndarray:
        """heights[:n_open], the open containers' top views."""
        return self.heights[: self.n_open]

    def fitting_extents(self, box: Box) -> tuple[np.ndarray, np.ndarray]:
        """Orientations of `box` that fit this container type (InvalidInput if none)."""
        return box.fitting_extents(self.container)

    def known_unfit(self, ext: np.ndarray) -> bool:
        """Whether a full search already found no open container that takes any of these extents."""
        return ext.tobytes() in self._unfit_open

    def note_unfit(self, ext: np.ndarray) -> None:
        """Record that a full search of every open container found no feasible anchor for `ext`."""
        self._unfit_open.add(ext.tobytes())

    # -- the rule ----------------------------------------------------------------------------------

    def check(self, p: Placement) -> str | None:
        """Why `p` is infeasible in the current state, or None when it is feasible."""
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
        if p.x < 0 or p.y < 0 or p.x + p.dx > spec.length or p.y + p.dy > spec.width:
            return "footprint is not inside the container"
        hm = self._heights_for(p.container)
        z = kernels.rest_level(hm, p.x, p.y, p.dx, p.dy, p.dz, spec.height, int(self.support))
        if z < 0:
            top = int(hm[p.x : p.x + p.dx, p.y : p.y + p.dy].max())
            if top + p.dz > spec.height:
                return "box would stick out of the container's top"
            return f"footprint is not supported under the {self.support.label!r} rule"
        if z != p.z:
            return f"box must rest at z={z}, not z={p.z}"
        return None

    def _heights_for(self, c: int) -> np.ndarray:
        if c < self.n_open:
            return self.heights[c]
        return np.zeros((self.container.length, self.container.width), dtype=np.int32)

    # -- changing ----------------------------------------------------------------------------------

    def place(self, p: Placement) -> None:
        """Apply a feasible placement (opening container n_open if p.container == n_open).

        Raises InvalidInput, leaving the state unchanged, when the placement breaks a rule.
        """
        reason = self.check(p)
        if reason is not None:
            raise InvalidInput(f"infeasible placement {p}: {reason}")
        if p.container == self.n_open:
            self._open()
        self._grow_points(self.n_points + 4)
        kernels.apply_box(self.heights[p.container], p.x, p.y, p.dx, p.dy, p.z + p.dz)
        self.n_points = kernels.update_points(
            self.points,
            self.n_points,
            p.container,
            p.x,
            p.y,
            p.dx,
            p.dy,
            self.container.length,
            self.container.width,
        )
        self.packed_volume[p.container] += p.volume
        self.placements.append(p)
        self._unfit_open.clear()

    def _open(self) -> None:
        c = self.n_open
        need = min(c + 2, self.max_containers)  # keep an empty row for the next container
        if self.heights.shape[0] < need:
            new_cap = min(max(need, 2 * self.heights.shape[0]), self.max_containers)
            grown = np.zeros((new_cap, self.container.length, self.container.width), dtype=np.int32)
            grown[: self.heights.shape[0]] = self.heights
            self.heights = grown
        self.n_open += 1
        self._grow_points(self.n_points + 1)
        self.points[self.n_points] = (c, 0, 0)
        self.n_points += 1

    def _grow_points(self, need: int) -> None:
        if self.points.shape[0] < need:
            grown = np.zeros((max(need, 2 * self.points.shape[0]), 3), dtype=np.int32)
            grown[: self.n_points] = self.points[: self.n_points]
            self.points = grown
