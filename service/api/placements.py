"""/v1/shipments/{id}/placements: place one box (idempotent on box_id), optionally looking ahead;
/v1/shipments/{id}/picks: place the one of the buffered boxes the service chooses;
/v1/shipments/{id}/orders: a whole order, planned and committed in one transaction."""

from __future__ import annotations

from fastapi import APIRouter, Request, Response
from starlette.concurrency import run_in_threadpool

from service.engine import Grid
from service.packing import OrderResult, PlaceResult

from .deps import COMMON, Context, ShipmentPath, checked_id, context, created, placement_view
from .limits import checked_boxes, checked_upcoming, measured_box
from .schemas import OrderCreate, OrderOut, PickCreate, PlacementCreate, PlacementOut

router = APIRouter(prefix="/v1/shipments", tags=["placements"])


@router.post(
    "/{shipment_id}/placements",
    **created(PlacementOut, "This box_id was already placed with this box: the same answer", *COMMON, 404, 409),
)
async def place_box(
    shipment_id: ShipmentPath,
    body: PlacementCreate,
    request: Request,
    response: Response,
) -> PlacementOut:
    """Decide where the box goes, commit it to the shipment's log, answer with the placement.
    `upcoming` (0-32 boxes, not placed) lets the decision look ahead; a retry of a placed box_id
    answers the stored placement whatever `upcoming` says.

    201: placed now. 200: this box_id was placed before with the same size and vertical (the
    stored answer). 409: box_id used with another box, or the shipment is closed. 422 with type
    ending `no-feasible-position`: nothing fits and max_containers is reached (nothing changed).
    """
    result, grid = await run_in_threadpool(_place, context(request), checked_id(shipment_id), body)
    if not result.created:
        response.status_code = 200
    return placement_view(result.row, grid, result.type_names)


# The sizes become cells by the shipment's grid, which the Packer knows (from its cache, else the
# store): looked up and used in the same worker thread as the decision, one hop off the event loop.


def _place(ctx: Context, sid: str, body: PlacementCreate) -> tuple[PlaceResult, Grid]:
    grid = ctx.packer.grid(ctx.tenant, sid)
    box = measured_box(body, grid, ctx.settings)
    upcoming = checked_upcoming(body.upcoming, grid, ctx.settings)
    return ctx.packer.place(ctx.tenant, sid, body.box_id, box, upcoming), grid


def _pick(ctx: Context, sid: str, body: PickCreate) -> tuple[PlaceResult, Grid]:
    grid = ctx.packer.grid(ctx.tenant, sid)
    boxes = checked_boxes(body.boxes, grid, ctx.settings)
    upcoming = checked_upcoming(body.upcoming, grid, ctx.settings)
    return ctx.packer.pick(ctx.tenant, sid, boxes, upcoming), grid


def _order(ctx: Context, sid: str, body: OrderCreate) -> tuple[OrderResult, Grid]:
    grid = ctx.packer.grid(ctx.tenant, sid)
    boxes = checked_boxes(body.boxes, grid, ctx.settings)
    return ctx.packer.order(ctx.tenant, sid, boxes, body.sequence, body.dry_run), grid


@router.post(
    "/{shipment_id}/picks",
    **created(PlacementOut, "A box of the list was already placed with this box: a retry", *COMMON, 404, 409),
)
async def pick_box(
    shipment_id: ShipmentPath,
    body: PickCreate,
    request: Request,
    response: Response,
) -> PlacementOut:
    """Choose which of the buffered boxes to place now and where; commit it; answer its placement
    (`box_id` says which). The client takes that box out of its buffer.

    201: placed now. 200: a box of the list was already placed in this shipment with the same box
    (a retry; nothing new placed). 409: a listed box_id was placed with another box, or the shipment
    is closed. 422 `no-feasible-position`: none of the boxes fits (nothing changed); 422 invalid-input:
    a box or an upcoming box fits the container in no allowed orientation, a box_id listed twice.
    """
    result, grid = await run_in_threadpool(_pick, context(request), checked_id(shipment_id), body)
    if not result.created:
        response.status_code = 200
    return placement_view(result.row, grid, result.type_names)


@router.post(
    "/{shipment_id}/orders",
    **created(OrderOut, "A retry of a committed order (the same result), or a dry run", *COMMON, 404, 409),
)
async def load_order(
    shipment_id: ShipmentPath,
    body: OrderCreate,
    request: Request,
    response: Response,
) -> OrderOut:
    """Plan a whole order and commit its placements in one transaction (all or none).

    201: planned and committed. 200: a retry of a committed order (same box_ids and boxes: the same
    result), or `dry_run: true` (the plan; nothing stored). 409: a box_id of the order was placed by
    another request (or with another box), or the shipment is closed. 422 `no-feasible-position`: no
    box of the order fits (nothing changed); 422 invalid-input: a box too large for the container, a
    box_id listed twice, more than 5000 boxes. 413: the body is over the orders limit.
    """
    result, grid = await run_in_threadpool(_order, context(request), checked_id(shipment_id), body)
    if not result.created:
        response.status_code = 200
    return OrderOut(
        placements=[placement_view(r, grid, result.type_names) for r in result.rows],
        unplaced=list(result.unplaced),
        containers_used=result.containers_used,
        fill=result.fill,
        cost=result.cost,
    )
