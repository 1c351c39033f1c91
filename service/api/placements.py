"""/v1/shipments/{id}/placements: place one box (idempotent on box_id), optionally looking ahead;
/v1/shipments/{id}/picks: place the one of the buffered boxes the service chooses;
/v1/shipments/{id}/orders: a whole order, planned and committed in one transaction.

The placement route is the hot one (a robot's every box), so it has a fast path, `PlacementFastPath`:
an ASGI middleware inside the Guard that serves POST /v1/shipments/{id}/placements without FastAPI's
routing, dependency solving and response validation (py-spy under load put those at about a third of
the server's CPU per placement, more than the decision). It runs the same `_place` and the same
`placement_view` as the route below, validates the body with the same model (json.loads, then
`PlacementCreate.model_validate`, as FastAPI does), and renders refusals with the same
`refusal_response`. A body that does not parse or validate is handed, replayed, to the FastAPI route,
so every 400 / 422 answer is the route's own. PACKING_FAST_PLACEMENTS=false turns it off.
"""

from __future__ import annotations

import asyncio
import json
import re
from typing import Any

from fastapi import APIRouter, Request, Response
from pydantic import ValidationError
from starlette.concurrency import run_in_threadpool
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from service.engine import Grid
from service.packing import OrderResult, PlaceResult

from .deps import COMMON, Context, ShipmentPath, checked_id, context, created, placement_view, scope_context
from .guard import TENANT_KEY
from .limits import checked_boxes, checked_upcoming, measured_box
from .problems import refusal_response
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


_PLACEMENTS = re.compile(r"/v1/shipments/([^/]+)/placements")
_JSON_HEADERS = [(b"content-type", b"application/json")]


class PlacementFastPath:
    """POST /v1/shipments/{id}/placements served straight from ASGI (see the module's doc); every
    other request goes on to `app`. Sits inside the Guard, which has authenticated the tenant,
    checked the content type and limits the body."""

    def __init__(self, app: ASGIApp):
        self.app = app
        # the route this path stands in for: the Guard labels its latency metric with the route's path
        self.route = next(r for r in router.routes if getattr(r, "endpoint", None) is place_box)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        match = _PLACEMENTS.fullmatch(scope["path"]) if scope["type"] == "http" else None
        if match is None or scope["method"] != "POST" or TENANT_KEY not in scope:
            await self.app(scope, receive, send)
            return
        chunks = []
        while True:
            message = await receive()
            if message["type"] == "http.disconnect":
                return  # the client is gone before sending its box: nothing to do
            chunks.append(message.get("body", b""))
            if not message.get("more_body", False):
                break
        body = b"".join(chunks)
        try:
            parsed = PlacementCreate.model_validate(json.loads(body))
        except (ValueError, ValidationError):  # JSONDecodeError and UnicodeDecodeError are ValueErrors
            # the route answers the same body with its own 400 / 422 problem
            await self.app(scope, _replay(body, receive), send)
            return
        scope["route"] = self.route
        # the app's own threads (service.app's lifespan) rather than anyio's shared limiter: run_in_executor
        # is one hand-off, where anyio.to_thread costs several context lookups per call (each a getpid
        # call). A plain placement (one decision) goes through the lane, one at a time by default
        # (Settings.placement_lane_threads: fewer GIL hand-overs); one that looks ahead (roll-outs of up to
        # 32 boxes) through the pool, so that it never holds up the plain ones queued behind it.
        state = scope["app"].state
        pool = state.placement_pool if parsed.upcoming else state.placement_lane
        loop = asyncio.get_running_loop()
        status, headers, content = await loop.run_in_executor(
            pool, self._answer, scope_context(scope), scope["path"], match[1], parsed
        )
        await send({"type": "http.response.start", "status": status, "headers": headers})
        await send({"type": "http.response.body", "body": content})

    def _answer(
        self, ctx: Context, path: str, shipment_id: str, body: PlacementCreate
    ) -> tuple[int, list[Any], bytes]:
        """(status, headers, body) of the answer, in the worker thread: decision, commit and rendering
        in one hop off the event loop."""
        try:
            result, grid = _place(ctx, checked_id(shipment_id), body)
            view = placement_view(result.row, grid, result.type_names)
            content = view.__pydantic_serializer__.to_json(view)
            headers = [*_JSON_HEADERS, (b"content-length", str(len(content)).encode())]
            return (201 if result.created else 200), headers, content
        except Exception as exc:
            refusal = refusal_response(exc, "POST", path)
            return refusal.status_code, refusal.raw_headers, bytes(refusal.body)


def _replay(body: bytes, receive: Receive) -> Receive:
    """A receive that hands the app the body already read, then the connection's own messages."""
    sent = False

    async def replay() -> Message:
        nonlocal sent
        if not sent:
            sent = True
            return {"type": "http.request", "body": body, "more_body": False}
        return await receive()

    return replay
