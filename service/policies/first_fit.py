"""First fit (the seed's baseline): the first feasible anchor scanning the top view from the top
left, row by row; if no open container has one for this orientation, the next orientation is tried.
"""

from __future__ import annotations

from service.engine import Box, Placement, ShipmentState, kernels

from .base import scan_choose


class FirstFit:
    name = "first_fit"

    def choose(self, state: ShipmentState, box: Box) -> Placement | None:
        return scan_choose(state, box, kernels.MODE_FIRST)
