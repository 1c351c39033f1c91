"""Deepest-bottom-left (reference): over every cell and orientation, the lowest resting level z,
then the lowest x, then the lowest y; containers in order (any anchor in an earlier container wins).
"""

from __future__ import annotations

from service.engine import Box, Placement, ShipmentState, kernels

from .base import scan_choose


class DeepestBottomLeft:
    name = "dbl"

    def choose(self, state: ShipmentState, box: Box) -> Placement | None:
        return scan_choose(state, box, kernels.MODE_DBL)
