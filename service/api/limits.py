"""The configurable size limits (Settings.max_side, max_cells, max_containers), checked here.

Pydantic checks the static rules (integers >= 1); these depend on settings, so they are checked
after parsing and answered 422 invalid-input. Box sides share the side limit: a longer box fits
no container, and the bound keeps every value far inside int64 for the kernels.
"""

from __future__ import annotations

from collections.abc import Sequence

from service.engine import Box
from service.settings import Settings

from .problems import Problem, ProblemType
from .schemas import BoxIn, ShipmentCreate, Size, UpcomingBox


def _over(size: Size, limit: int) -> list[str]:
    sides = (("length", size.length), ("width", size.width), ("height", size.height))
    return [f"{name} {value}" for name, value in sides if value > limit]


def check_shipment(body: ShipmentCreate, settings: Settings) -> None:
    c = body.container
    over = _over(c, settings.max_side)
    if over:
        raise Problem(ProblemType.INVALID_INPUT, f"container {', '.join(over)} over the limit of {settings.max_side}")
    cells = c.length * c.width
    if cells > settings.max_cells:
        raise Problem(
            ProblemType.INVALID_INPUT,
            f"container footprint {c.length}x{c.width} = {cells} cells is over the limit of {settings.max_cells}",
        )
    if body.max_containers > settings.max_containers:
        raise Problem(
            ProblemType.INVALID_INPUT,
            f"max_containers {body.max_containers} is over the limit of {settings.max_containers}",
        )


def check_box(size: Size, settings: Settings, what: str = "box") -> None:
    over = _over(size, settings.max_side)
    if over:
        raise Problem(ProblemType.INVALID_INPUT, f"{what} {', '.join(over)} over the limit of {settings.max_side}")


def checked_boxes(boxes: Sequence[BoxIn], settings: Settings) -> list[tuple[str, Box]]:
    """A pick's or an order's listed boxes as (box_id, Box), each checked against the side limit."""
    for n, b in enumerate(boxes):
        check_box(b.size, settings, f"box #{n} ({b.box_id!r})")
    return [(b.box_id, b.box()) for b in boxes]


def checked_upcoming(upcoming: Sequence[UpcomingBox], settings: Settings) -> list[Box]:
    """A request's upcoming boxes as Boxes, each checked against the side limit."""
    for n, box in enumerate(upcoming):
        check_box(box.size, settings, f"upcoming box #{n}")
    return [u.box() for u in upcoming]
