"""Sizes to cells, and the configurable size limits (Settings.max_side, max_cells, max_containers).

Pydantic checks the static rules (numbers > 0); the grid and the limits depend on the shipment and
the settings, so they are applied after parsing and answered 422 invalid-input. The limits bound
CELLS (what the kernels and the memory cost scale with), whatever the unit. Box sides share the
side limit: a longer box fits no container, and the bound keeps every value far inside int64 for
the kernels (it is checked before the engine's Box sees the cells).
"""

from __future__ import annotations

from collections.abc import Sequence

from service.engine import Box, ContainerSpec, Grid, InvalidInput
from service.engine.units import plain
from service.settings import Settings

from .problems import Problem, ProblemType
from .schemas import BoxIn, ShipmentCreate, UpcomingBox


def _invalid(exc: InvalidInput) -> Problem:
    return Problem(ProblemType.INVALID_INPUT, str(exc))


def _over(grid: Grid, what: str, cells: Sequence[int], limit: int) -> None:
    names = ("length", "width", "height")
    over = [f"{name} {cell} cells" for name, cell in zip(names, cells, strict=True) if cell > limit]
    if over:
        unit = "" if grid.is_centimetre_cells else f" of {plain(grid.resolution)} {grid.unit}"
        hint = "" if grid.is_centimetre_cells else " (a coarser resolution makes fewer cells)"
        raise Problem(ProblemType.INVALID_INPUT, f"{what} {', '.join(over)}{unit} over the limit of {limit}{hint}")


def shipment_grid(body: ShipmentCreate, settings: Settings) -> tuple[Grid, ContainerSpec]:
    """The shipment's grid and its container in cells (each side rounded down), within the limits."""
    c = body.container
    try:
        grid = Grid.of(body.unit, body.resolution)
        cells = [grid.container_cells(f"container {n}", v) for n, v in zip(
            ("length", "width", "height"), (c.length, c.width, c.height), strict=True)]
    except InvalidInput as exc:
        raise _invalid(exc) from None
    _over(grid, "container", cells, settings.max_side)
    footprint = cells[0] * cells[1]
    if footprint > settings.max_cells:
        raise Problem(
            ProblemType.INVALID_INPUT,
            f"container footprint {cells[0]}x{cells[1]} = {footprint} cells is over the limit of {settings.max_cells}"
            + ("" if grid.is_centimetre_cells else " (a coarser resolution makes fewer cells)"),
        )
    if body.max_containers > settings.max_containers:
        raise Problem(
            ProblemType.INVALID_INPUT,
            f"max_containers {body.max_containers} is over the limit of {settings.max_containers}",
        )
    length, width, height = cells
    return grid, ContainerSpec(length, width, height, body.max_weight)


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
