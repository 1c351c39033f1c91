"""The policy interface, and the scan helper the three baselines share."""

from __future__ import annotations

from typing import Protocol

import numpy as np

from service.engine import Box, Placement, ShipmentState, kernels


class Policy(Protocol):
    """Chooses where a box goes. Never changes the state: the caller applies the placement."""

    name: str

    def choose(self, state: ShipmentState, box: Box) -> Placement | None:
        """A feasible placement for `box`, or None when it fits nowhere (and no container may open).

        Raises InvalidInput when the box cannot fit even an empty container.
        """
        ...


def placement_from(box: Box, orient_idx: np.ndarray, row: np.ndarray, score: float | None = None) -> Placement:
    """Build a Placement from a kernel result row (c, x, y, z, o), o indexing `orient_idx`."""
    c, x, y, z, o = (int(v) for v in row[:5])
    orientation = box.orientations[int(orient_idx[o])]
    return Placement(c, x, y, z, orientation.dx, orientation.dy, orientation.dz, orientation.name, score)


def scan_choose(state: ShipmentState, box: Box, mode: int) -> Placement | None:
    """Run the baselines' full scan over the open containers, then over a new one if allowed."""
    ext, orient_idx = state.fitting_extents(box)
    out = np.empty(5, dtype=np.int64)
    height, support = state.container.height, int(state.support)
    if state.n_open and not state.known_unfit(ext):
        if kernels.scan(state.heights, 0, state.n_open, height, ext, support, mode, out):
            return placement_from(box, orient_idx, out)
        state.note_unfit(ext)
    if state.can_open and kernels.scan(state.heights, state.n_open, state.n_open + 1, height, ext, support, mode, out):
        return placement_from(box, orient_idx, out)
    return None
