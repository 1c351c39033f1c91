"""The packing engine: the world's rules, in one place. Imports nothing else of this project.

The world (the PackMan seed's, exactly):

- Container: integers length L (x), width W (y), height H (z), in grid cells (1 cell = 1 cm).
  Its top view is a heightmap, an int32 array of shape (L, W) indexed [x, y]: the level up to
  which each column is filled. (The seed's grid is 45 x 80, W x L.)
- Box: integers length, width, height >= 1 and `vertical`, the dimensions that may point up
  (default all three; "this side up" = only height). Each allowed up-dimension gives two
  orientations (the other two sides swapped); duplicates are removed: 1 to 6 distinct extents.
- Placement: container index c, minimum corner (x, y, z), extent (dx, dy, dz).
- Feasible iff the footprint [x, x+dx) x [y, y+dy) is inside the container; z is the maximum of
  the heightmap over the footprint (a box rests on what is under it: it never floats and never
  goes below a placed box); z + dz <= H; and the support rule holds:
  `corners` (the seed's, default): the four corner cells of the footprint are all at level z;
  `full`: every footprint cell is at z; `none`: nothing further.
  Placing sets the footprint to z + dz.
- Shipment: at most `max_containers` containers, opened in order. A policy looks at every open
  container and opens a new one only when none of them has a feasible placement. If none fits
  and the maximum is reached, the answer is "no feasible position" and the state is unchanged.

Modules: `world` (value types), `kernels` (numba hot path), `shipment` (the mutable state),
`units` (a shipment's unit and resolution: sizes in mm, cm or inches, with decimals, to cells).
"""

from .kernels import warm_up
from .shipment import ShipmentState
from .units import UNITS, Grid
from .world import (
    DIMENSIONS,
    SUPPORT_NAMES,
    Box,
    ContainerSpec,
    InvalidInput,
    Orientation,
    Placement,
    Support,
    ordered_dimensions,
)

__all__ = [
    "DIMENSIONS",
    "SUPPORT_NAMES",
    "UNITS",
    "Box",
    "ContainerSpec",
    "Grid",
    "InvalidInput",
    "Orientation",
    "Placement",
    "ShipmentState",
    "Support",
    "ordered_dimensions",
    "warm_up",
]
