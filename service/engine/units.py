"""Units and the grid: how sizes a warehouse sends (mm, cm, inches, with decimals) become cells.

The engine works in integer grid cells. A shipment's `Grid` says what one cell is: `resolution`
(the cell's side) in `unit`. Rounding never lets a box overlap another or a wall:
- a box's side in cells is its size divided by the resolution, rounded UP (a box never gets
  smaller, so the cells it occupies hold the real box);
- a container's side is rounded DOWN (the grid never reaches past its walls).
Both cost space (at most one cell per box side, less than one per container side); the README's
"Units and resolution" section measures what.

Arithmetic is decimal: a float is taken as the shortest decimal that reads back as it (its repr,
which is what a JSON number such as 12.3 parses to), so 12.3 mm at 0.1 mm is exactly 123 cells,
not 122.99999999999999 rounded to 122.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from decimal import ROUND_CEILING, ROUND_FLOOR, Decimal
from typing import Final

from .world import InvalidInput

UNITS: Final = ("cm", "in", "mm")
"""The units a shipment may be measured in, alphabetically (the API lists them in this order)."""

CENTIMETRE: Final = {"cm": Decimal(1), "mm": Decimal(10), "in": Decimal(1) / Decimal("2.54")}
"""One centimetre in each unit: the default resolution (a 1 cm cell) of a shipment in that unit."""

Number = int | float


def _decimal(name: str, value: object) -> Decimal:
    # bool is an int subclass: True as a size is a client bug, not 1
    if isinstance(value, bool) or not isinstance(value, (int, float, Decimal)):
        raise InvalidInput(f"{name} must be a number, got {value!r}")
    if isinstance(value, float) and not math.isfinite(value):
        raise InvalidInput(f"{name} must be a finite number, got {value!r}")
    exact = Decimal(repr(value)) if isinstance(value, float) else Decimal(value)
    if not exact.is_finite() or exact <= 0:
        raise InvalidInput(f"{name} must be > 0, got {value!r}")
    return exact


def plain(value: Decimal) -> Number:
    """A decimal as the JSON number a client expects back: an int when whole, else the nearest float."""
    if value == value.to_integral_value():
        return int(value)
    return float(value)


@dataclass(frozen=True)
class Grid:
    """What one grid cell is: a cube of side `resolution`, in `unit`.

    resolution: the cell's side in `unit` (e.g. 5 with unit "mm": 5 mm cells); Decimal, > 0, held as
        the decimal of the nearest double (1 cm in inches is 0.3937007874015748).
    """

    unit: str = "cm"
    resolution: Decimal = Decimal(1)

    def __post_init__(self) -> None:
        if self.unit not in UNITS:
            raise InvalidInput(f"unit must be one of {', '.join(UNITS)}; got {self.unit!r}")
        exact = _decimal("resolution", self.resolution)
        # as the float it is stored as (both stores keep a double), so a shipment read back from the
        # store has exactly the grid it was created with
        object.__setattr__(self, "resolution", Decimal(repr(float(exact))))

    @classmethod
    def of(cls, unit: str = "cm", resolution: Number | Decimal | None = None) -> Grid:
        """The grid of a shipment: `resolution` None means a 1 cm cell, written in `unit`."""
        if unit not in UNITS:
            raise InvalidInput(f"unit must be one of {', '.join(UNITS)}; got {unit!r}")
        return cls(unit, CENTIMETRE[unit] if resolution is None else _decimal("resolution", resolution))

    @property
    def is_centimetre_cells(self) -> bool:
        """Whether sizes are already cells (unit cm, resolution 1): the fast path, no arithmetic."""
        return self.unit == "cm" and self.resolution == 1

    def box_cells(self, name: str, size: Number | Decimal) -> int:
        """A box side in cells: size / resolution rounded up (>= 1 for any size > 0)."""
        cells = (_decimal(name, size) / self.resolution).to_integral_value(rounding=ROUND_CEILING)
        return int(cells)

    def container_cells(self, name: str, size: Number | Decimal) -> int:
        """A container side in cells: size / resolution rounded down; < 1 cell is refused."""
        exact = _decimal(name, size)
        cells = int((exact / self.resolution).to_integral_value(rounding=ROUND_FLOOR))
        if cells < 1:
            raise InvalidInput(
                f"{name} {plain(exact)} {self.unit} is less than one grid cell ({plain(self.resolution)} {self.unit})"
            )
        return cells

    def measure(self, cells: int) -> Number:
        """A length of `cells` grid cells, in the unit (exact decimal, then a plain JSON number)."""
        if self.is_centimetre_cells:
            return int(cells)
        return plain(self.resolution * int(cells))


CENTIMETRE_CELLS: Final = Grid()
"""The default grid: 1 cm cells, sizes in cm (what every shipment had before units)."""
