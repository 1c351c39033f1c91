"""The configurable size limits (Settings.max_side, max_cells, max_containers), checked here.

Pydantic checks the static rules (integers >= 1); these depend on settings, so they are checked
after parsing and answered 422 invalid-input. Box sides share the side limit: a longer box fits
no container, and the bound keeps every value far inside int64 for the kernels.
"""

from __future__ import annotations

from collections.abc import Sequence

from fastapi.exceptions import RequestValidationError

from service.engine import Box
from service.settings import Settings

from .problems import Problem, ProblemType
from .schemas import BoxIn, ShipmentCreate, Size, UpcomingBox


def _over(size: Size, limit: int) -> list[str]:
    sides = (("length", size.length), ("width", size.width), ("height", size.height))
    return [f"{name} {value}" for name, value in sides if value > limit]


def check_shipment(body: ShipmentCreate, settings: Settings) -> None:
    """The settings' limits, and the rules between fields no schema states (one of container and
    container_types, distinct type names, a sequence of listed names)."""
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
    sizes = [(f"container type {t.name!r}", Size(length=t.length, width=t.width, height=t.height)) for t in types]
    if types:  # the arrays of a shipment of several types are padded to the largest length and width
        frame = Size(length=max(t.length for t in types), width=max(t.width for t in types), height=1)
        sizes.append(("the container types' largest length x largest width", frame))
    if body.container is not None:
        sizes = [("container", body.container)]
    for what, c in sizes:
        over = _over(c, settings.max_side)
        if over:
            raise Problem(ProblemType.INVALID_INPUT, f"{what} {', '.join(over)} over the limit of {settings.max_side}")
        cells = c.length * c.width
        if cells > settings.max_cells:
            raise Problem(
                ProblemType.INVALID_INPUT,
                f"{what} footprint {c.length}x{c.width} = {cells} cells is over the limit of {settings.max_cells}",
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
