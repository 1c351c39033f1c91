"""Column building (the seed's baseline): build towers, i.e. the feasible anchor with the highest
resting level z over every open container and orientation. Not stable for a robot, as the seed says.
"""

from __future__ import annotations

from service.engine import Box, Placement, ShipmentState, kernels

from .base import scan_choose


class ColumnBuilding:
    name = "column_building"

    def choose(self, state: ShipmentState, box: Box) -> Placement | None:
        return scan_choose(state, box, kernels.MODE_HIGHEST)
