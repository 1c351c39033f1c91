"""Heightmap minimisation (reference; Wang & Hauser 2019): over every cell and orientation, the
placement that least increases the sum of the top view, i.e. the box's volume plus the void it traps
under itself; ties to the lower level, then lower x, then y; containers in order.
"""

from __future__ import annotations

from service.engine import Box, Placement, ShipmentState, kernels

from .base import scan_choose


class HeightmapMinimisation:
    name = "hm"

    def choose(self, state: ShipmentState, box: Box) -> Placement | None:
        return scan_choose(state, box, kernels.MODE_HM)
