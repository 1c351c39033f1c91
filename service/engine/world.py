"""Value types of the packing world: containers, boxes, orientations, placements.

Units: every size and coordinate is an integer number of grid cells (1 cell = 1 cm); weights and
loads are kilograms (floats).
Axes: x along the container's length, y along its width, z up.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Collection
from dataclasses import dataclass, field
from functools import cached_property, lru_cache

import numpy as np

from . import kernels

DIMENSIONS = ("length", "width", "height")
"""The three box dimensions, in the order used for `vertical` and orientation names."""

_LETTER = {"length": "l", "width": "w", "height": "h"}


def ordered_dimensions(names: Collection[str]) -> tuple[str, ...]:
    """The DIMENSIONS among `names`, once each, in DIMENSIONS order: the canonical form of `vertical`."""
    return tuple(d for d in DIMENSIONS if d in names)


class InvalidInput(ValueError):
    """Raised for input the engine refuses; the shipment state is left unchanged."""


class Support(enum.IntEnum):
    """What a box must rest on. The integer values are the codes the numba kernels take; the
    lower-case member names (`label`) are the names everything outside the engine uses."""

    NONE = kernels.NONE
    """Only the no-floating rule: z is the maximum height under the footprint."""
    CORNERS = kernels.CORNERS
    """The seed's rule (default): the four corner cells of the footprint are all at level z."""
    FULL = kernels.FULL
    """Every footprint cell is at level z."""

    @classmethod
    def parse(cls, value: str | Support) -> Support:
        if isinstance(value, Support):
            return value
        refusal = f"support must be one of {', '.join(s.label for s in cls)}; got {value!r}"
        if not isinstance(value, str):
            # str(None) is "None", which would silently select Support.NONE
            raise InvalidInput(refusal)
        try:
            return cls[value.upper()]
        except KeyError:
            raise InvalidInput(refusal) from None

    @property
    def label(self) -> str:
        return self.name.lower()


SUPPORT_NAMES: tuple[str, ...] = tuple(sorted(s.label for s in Support))
"""Every Support label, alphabetically ("corners", "full", "none"): the order the API and the store list them in."""


def _check_side(name: str, value: object) -> int:
    # bool is an int subclass; True as a side length is a client bug, not 1 cm.
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise InvalidInput(f"{name} must be an integer number of grid cells, got {value!r}")
    if value < 1:
        raise InvalidInput(f"{name} must be >= 1, got {value}")
    return int(value)


def _check_kg(name: str, value: object, positive: bool = False) -> float:
    # bool is an int subclass: true as a weight is a client bug, not 1 kg
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InvalidInput(f"{name} must be a number of kilograms, got {value!r}")
    kg = float(value)
    if not math.isfinite(kg):
        raise InvalidInput(f"{name} must be a finite number of kilograms, got {value!r}")
    if kg < 0 or (positive and kg == 0):
        raise InvalidInput(f"{name} must be {'> 0' if positive else '>= 0'} kg, got {value!r}")
    return kg


@dataclass(frozen=True)
class ContainerSpec:
    """A container type. length (x), width (y), height (z), in grid cells; max_weight: its payload, kg
    (None: no limit); name and cost: what a shipment choosing among several types knows it by and pays
    per container of it (any unit, the same for every type of a shipment)."""

    length: int
    width: int
    height: int
    max_weight: float | None = None
    name: str = ""
    cost: float = 0.0

    def __post_init__(self) -> None:
        for name in DIMENSIONS:
            object.__setattr__(self, name, _check_side(f"container {name}", getattr(self, name)))
        if self.max_weight is not None:
            object.__setattr__(self, "max_weight", _check_kg("container max_weight", self.max_weight, positive=True))
        if not isinstance(self.name, str):
            raise InvalidInput(f"container name must be a string, got {self.name!r}")
        cost = self.cost
        if isinstance(cost, bool) or not isinstance(cost, (int, float)) or not math.isfinite(cost) or cost < 0:
            raise InvalidInput(f"container cost must be a finite number >= 0, got {cost!r}")
        object.__setattr__(self, "cost", float(cost))

    def holds(self, box: Box) -> bool:
        """Whether an empty container of this type takes `box` (in some allowed orientation, by weight)."""
        try:
            box.fitting_extents(self)
        except InvalidInput:
            return False
        return True

    @property
    def payload(self) -> float:
        """max_weight, or infinity when there is no limit."""
        return math.inf if self.max_weight is None else self.max_weight

    @property
    def volume(self) -> int:
        return self.length * self.width * self.height

    @property
    def cells(self) -> int:
        """Number of heightmap cells, length x width."""
        return self.length * self.width

    @staticmethod
    def frame(types: Collection[ContainerSpec]) -> ContainerSpec:
        """The box around several container types (each side its largest): what the arrays of a shipment
        of several types are padded to."""
        return ContainerSpec(
            max(t.length for t in types), max(t.width for t in types), max(t.height for t in types)
        )


@dataclass(frozen=True)
class Orientation:
    """One way to put a box down: its extent along x, y, z and a three-letter name.

    The name says which box dimension lies along x, y and z: "wlh" means width along x,
    length along y, height up.
    """

    name: str
    dx: int
    dy: int
    dz: int


@dataclass(frozen=True)
class Box:
    """A cuboid parcel. Sides in grid cells; `vertical` lists the dimensions allowed to point up.

    Each allowed up-dimension gives two orientations (the other two sides swapped); duplicates
    from equal sides are removed, so a box has 1 to 6 distinct orientations.
    weight: kg (0: weightless, the default, so boxes without a weight change no load or payload);
    max_load: kg it may carry on its top, directly and through the boxes above it (None: unlimited;
    0: fragile, nothing with a weight may rest on it).
    """

    length: int
    width: int
    height: int
    vertical: frozenset[str] = field(default=frozenset(DIMENSIONS))
    weight: float = 0.0
    max_load: float | None = None

    def __post_init__(self) -> None:
        for name in DIMENSIONS:
            object.__setattr__(self, name, _check_side(f"box {name}", getattr(self, name)))
        vertical = self.vertical
        if isinstance(vertical, str):
            raise InvalidInput("vertical must be a list of dimension names, not a string")
        try:
            vertical = frozenset(vertical)
        except TypeError:
            raise InvalidInput(f"vertical must be a list of dimension names, got {vertical!r}") from None
        if not vertical:
            raise InvalidInput("vertical must name at least one of length, width, height")
        unknown = sorted(str(v) for v in vertical - set(DIMENSIONS))
        if unknown:
            raise InvalidInput(f"vertical has unknown dimensions {unknown}; allowed: length, width, height")
        object.__setattr__(self, "vertical", vertical)
        object.__setattr__(self, "weight", _check_kg("box weight", self.weight))
        if self.max_load is not None:
            object.__setattr__(self, "max_load", _check_kg("box max_load", self.max_load))

    @property
    def volume(self) -> int:
        return self.length * self.width * self.height

    @property
    def capacity(self) -> float:
        """max_load, or infinity when unlimited."""
        return math.inf if self.max_load is None else self.max_load

    @property
    def sides(self) -> tuple[int, int, int]:
        """(length, width, height)."""
        return (self.length, self.width, self.height)

    @cached_property
    def vertical_ordered(self) -> tuple[str, ...]:
        """`vertical` in canonical order (ordered_dimensions): how the placement log stores it."""
        return ordered_dimensions(self.vertical)

    @property
    def orientations(self) -> tuple[Orientation, ...]:
        """Distinct orientations, in a fixed order: up = height, then width, then length."""
        return _orientations(self.length, self.width, self.height, self.vertical)

    @property
    def extents(self) -> np.ndarray:
        """Orientation extents as an int64 array of shape (n_orientations, 3): dx, dy, dz."""
        return _extents(self.length, self.width, self.height, self.vertical)

    def fitting_extents(self, container: ContainerSpec) -> tuple[np.ndarray, np.ndarray]:
        """Extents of the orientations that fit an empty container, and their indices.

        Raises InvalidInput when no orientation fits: the box is larger than the container, or heavier
        than its payload.
        """
        if self.weight > container.payload + kernels.LOAD_TOLERANCE:
            raise InvalidInput(
                f"box {self.length}x{self.width}x{self.height} weighs {self.weight:g} kg, over the payload of "
                f"container {container.length}x{container.width}x{container.height} ({container.payload:g} kg)"
            )
        fitting = _fitting(self.length, self.width, self.height, self.vertical,
                           container.length, container.width, container.height)
        if fitting is None:
            raise InvalidInput(
                f"box {self.length}x{self.width}x{self.height} (vertical: {sorted(self.vertical)}) does not fit "
                f"container {container.length}x{container.width}x{container.height} in any allowed orientation"
            )
        return fitting


# A box's orientations depend on its sides and `vertical` only, so they are computed once per kind of box
# and shared by every Box of that kind (a service builds a new Box per request; the same few sizes recur).
# The arrays are shared: treat them as read-only (not flagged so, because numba compiles separate,
# uncached-at-warm-up specialisations for read-only arrays).
_KINDS_CACHED = 65536


@lru_cache(maxsize=_KINDS_CACHED)
def _orientations(length: int, width: int, height: int, vertical: frozenset[str]) -> tuple[Orientation, ...]:
    sides = {"length": length, "width": width, "height": height}
    result: list[Orientation] = []
    seen: set[tuple[int, int, int]] = set()
    for up in ("height", "width", "length"):
        if up not in vertical:
            continue
        a, b = (d for d in DIMENSIONS if d != up)
        for along_x, along_y in ((a, b), (b, a)):
            extent = (sides[along_x], sides[along_y], sides[up])
            if extent in seen:
                continue
            seen.add(extent)
            name = _LETTER[along_x] + _LETTER[along_y] + _LETTER[up]
            result.append(Orientation(name, *extent))
    return tuple(result)


@lru_cache(maxsize=_KINDS_CACHED)
def _extents(length: int, width: int, height: int, vertical: frozenset[str]) -> np.ndarray:
    orientations = _orientations(length, width, height, vertical)
    return np.array([(o.dx, o.dy, o.dz) for o in orientations], dtype=np.int64)


@lru_cache(maxsize=_KINDS_CACHED)
def _fitting(
    length: int, width: int, height: int, vertical: frozenset[str], c_length: int, c_width: int, c_height: int
) -> tuple[np.ndarray, np.ndarray] | None:
    """(extents, indices) of the orientations inside a c_length x c_width x c_height container; None if none."""
    ext = _extents(length, width, height, vertical)
    ok = (ext[:, 0] <= c_length) & (ext[:, 1] <= c_width) & (ext[:, 2] <= c_height)
    if not ok.any():
        return None
    idx = np.flatnonzero(ok)
    return np.ascontiguousarray(ext[idx]), idx


@dataclass(frozen=True)
class Placement:
    """Where a box goes: container index, minimum corner (x, y, z) and extent (dx, dy, dz).

    `orientation` names the box dimensions along x, y, z (see Orientation); `score` is the
    policy's score for this choice where it has one (WallE's stability score S).
    """

    container: int
    x: int
    y: int
    z: int
    dx: int
    dy: int
    dz: int
    orientation: str = ""
    score: float | None = None

    @property
    def volume(self) -> int:
        return self.dx * self.dy * self.dz
