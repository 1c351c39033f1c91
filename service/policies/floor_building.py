"""Floor building (the seed's baseline): pack layer by layer from the floor up, i.e. the feasible
anchor with the lowest resting level z over every open container and orientation.
"""

from __future__ import annotations

from service.engine import Box, Placement, ShipmentState, kernels

from .base import scan_choose


class FloorBuilding:
    name = "floor_building"

    def choose(self, state: ShipmentState, box: Box) -> Placement | None:
        return scan_choose(state, box, kernels.MODE_LOWEST)
