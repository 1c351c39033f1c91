"""Sizes to cells, and the configurable size limits (Settings.max_side, max_cells, max_containers).

Pydantic checks the static rules (numbers > 0); the grid and the limits depend on the shipment and
the settings, so they are applied after parsing and answered 422 invalid-input. The limits bound
CELLS (what the kernels and the memory cost scale with), whatever the unit. Box sides share the
side limit: a longer box fits no container, and the bound keeps every value far inside int64 for
the kernels (it is checked before the engine's Box sees the cells).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from fastapi.exceptions import RequestValidationError

from service.engine import Box, ContainerSpec, Grid, InvalidInput
from service.engine.units import plain
from service.settings import Settings

from .problems import Problem, ProblemType
from .schemas import BoxIn, ContainerTypeIn, ShipmentCreate, Size, UpcomingBox


def _invalid(exc: InvalidInput) -> Problem:
    return Problem(ProblemType.INVALID_INPUT, str(exc))


def _over(grid: Grid, what: str, cells: Sequence[int], limit: int) -> None:
    names = ("length", "width", "height")
    over = [f"{name} {cell} cells" for name, cell in zip(names, cells, strict=True) if cell > limit]
    if over:
        unit = "" if grid.is_centimetre_cells else f" of {plain(grid.resolution)} {grid.unit}"
        hint = "" if grid.is_centimetre_cells else " (a coarser resolution makes fewer cells)"
        raise Problem(ProblemType.INVALID_INPUT, f"{what} {', '.join(over)}{unit} over the limit of {limit}{hint}")


def _cells(grid: Grid, what: str, size: Size | ContainerTypeIn) -> tuple[int, int, int]:
    """A container's sides in cells (rounded down)."""
    try:
        return (
            grid.container_cells(f"{what} length", size.length),
            grid.container_cells(f"{what} width", size.width),
            grid.container_cells(f"{what} height", size.height),
        )
    except InvalidInput as exc:
        raise _invalid(exc) from None


def _check_footprint(grid: Grid, what: str, cells: Sequence[int], settings: Settings) -> None:
    _over(grid, what, cells, settings.max_side)
    footprint = cells[0] * cells[1]
    if footprint > settings.max_cells:
        raise Problem(
            ProblemType.INVALID_INPUT,
            f"{what} footprint {cells[0]}x{cells[1]} = {footprint} cells is over the limit of {settings.max_cells}"
            + ("" if grid.is_centimetre_cells else " (a coarser resolution makes fewer cells)"),
        )


@dataclass(frozen=True)
class ShipmentShape:
    """What a shipment's body says about its containers, on its grid (all sides in cells)."""

    grid: Grid
    container: ContainerSpec
    """The one container type; with several types, the frame they are padded to (the largest sides)."""
    types: tuple[ContainerSpec, ...]
    sequence: tuple[int, ...]
    """Positions in `types` of the declared first containers."""


def shipment_shape(body: ShipmentCreate, settings: Settings) -> ShipmentShape:
    """The shipment's grid and containers in cells (each side rounded down), within the settings' limits,
    and the rules between fields no schema states (one of container and container_types, distinct type
    names, a sequence of listed names)."""
    if body.container is None and body.container_types is None:
        # as before container_types existed: the schema's own "container: Field required"
        raise RequestValidationError([{"loc": ("body", "container"), "msg": "Field required", "type": "missing"}])
    if body.container is not None and body.container_types is not None:
        raise Problem(ProblemType.INVALID_INPUT, "give either `container` or `container_types`, not both")
    types = body.container_types or []
    if types and body.max_weight is not None:
        raise Problem(ProblemType.INVALID_INPUT, "with container_types each type has its own max_weight")
    if body.container_sequence and not types:
        raise Problem(ProblemType.INVALID_INPUT, "container_sequence names container_types; there are none")
    names = [t.name for t in types]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise Problem(ProblemType.INVALID_INPUT, f"container type names must be distinct: {twice} listed twice")
    unknown = sorted({n for n in body.container_sequence or () if n not in names})
    if unknown:
        raise Problem(ProblemType.INVALID_INPUT, f"container_sequence names unknown types {unknown}; listed: {names}")
    if len(body.container_sequence or ()) > body.max_containers:
        raise Problem(ProblemType.INVALID_INPUT, "container_sequence is longer than max_containers")
    try:
        grid = Grid.of(body.unit, body.resolution)
    except InvalidInput as exc:
        raise _invalid(exc) from None
    if body.container is not None:
        length, width, height = _cells(grid, "container", body.container)
        container = ContainerSpec(length, width, height, body.max_weight)
        _check_footprint(grid, "container", (length, width, height), settings)
        specs: tuple[ContainerSpec, ...] = ()
    else:
        specs = tuple(
            ContainerSpec(*_cells(grid, f"container type {t.name!r}", t), t.max_weight, t.name, t.cost) for t in types
        )
        for t in specs:
            _check_footprint(grid, f"container type {t.name!r}", (t.length, t.width, t.height), settings)
        container = ContainerSpec.frame(specs)  # what the shipment's arrays are padded to
        _check_footprint(grid, "the container types' largest length x largest width",
                         (container.length, container.width, 1), settings)
    sequence = tuple(names.index(n) for n in body.container_sequence or ())
    if body.max_containers > settings.max_containers:
        raise Problem(
            ProblemType.INVALID_INPUT,
            f"max_containers {body.max_containers} is over the limit of {settings.max_containers}",
        )
    return ShipmentShape(grid, container, specs, sequence)


def measured_box(box: UpcomingBox, grid: Grid, settings: Settings, what: str = "box") -> Box:
    """The engine's box on the shipment's grid (each side rounded up), within the side limit."""
    s = box.size
    if grid.is_centimetre_cells and type(s.length) is type(s.width) is type(s.height) is int:
        cells = [s.length, s.width, s.height]  # already cells: the common case, no arithmetic
    else:
        cells = [grid.box_cells(f"{what} {n}", v) for n, v in zip(
            ("length", "width", "height"), (s.length, s.width, s.height), strict=True)]
    _over(grid, what, cells, settings.max_side)
    length, width, height = cells
    return Box(
        length, width, height, vertical=frozenset(box.vertical), weight=box.weight or 0.0,
        max_load=0.0 if box.fragile else box.max_load,
    )


def checked_boxes(boxes: Sequence[BoxIn], grid: Grid, settings: Settings) -> list[tuple[str, Box]]:
    """A pick's or an order's listed boxes as (box_id, Box), each on the grid and within the side limit."""
    return [(b.box_id, measured_box(b, grid, settings, f"box #{n} ({b.box_id!r})")) for n, b in enumerate(boxes)]


def checked_upcoming(upcoming: Sequence[UpcomingBox], grid: Grid, settings: Settings) -> list[Box]:
    """A request's upcoming boxes as Boxes, each on the grid and within the side limit."""
    return [measured_box(u, grid, settings, f"upcoming box #{n}") for n, u in enumerate(upcoming)]
