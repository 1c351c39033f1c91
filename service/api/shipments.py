"""/v1/shipments: create (idempotent with an Idempotency-Key), list (cursor pages), read (with the
placement log), close, delete.

Decisions where the issue is silent:
- Idempotency-Key (IETF httpapi draft): a Structured Field string ("..."), or the same characters
  unquoted; 1-255 visible ASCII characters (no spaces), its `pattern` in the schema; else 422.
  The fingerprint of a request is the sha256 of its body as validated, defaults filled in, keys
  sorted: so {"container": C} and {"container": C, "max_containers": 16} are the same request,
  and a key is never compared with another tenant's.
  A repeat within PACKING_IDEMPOTENCY_KEY_HOURS answers 200 with the shipment as it is now; another
  body with the key answers 422 idempotency-key-reused. Deleting (or purging) a shipment frees its key.
- Listing: newest first by (created_at, id); the cursor is opaque (base64url of the last shipment's
  created_at and id), so a page never repeats or skips a shipment when newer ones are created
  meanwhile (they come before the first page). The cursor does not carry the filters: the client
  sends the same ones again. limit 1-100 (default 50); a cursor not issued here -> 400 bad-request.
"""

from __future__ import annotations

import base64
import binascii
import hashlib
import json
import re
from datetime import datetime
from typing import Annotated, Literal

from fastapi import APIRouter, Header, Query, Request, Response
from starlette.concurrency import run_in_threadpool

from service.engine import Grid
from service.store import ShipmentPage, ShipmentRow

from .deps import (
    BEARER,
    COMMON,
    ShipmentPath,
    checked_id,
    context,
    created,
    problems,
    shipment_detail,
    shipment_facts,
    shipment_view,
)
from .limits import shipment_shape
from .problems import Problem, ProblemType
from .schemas import PRINTABLE, ShipmentCreate, ShipmentDetail, ShipmentList, ShipmentOut, ShipmentSummary, Size

router = APIRouter(prefix="/v1/shipments", tags=["shipments"])

MAX_PAGE = 100
_CURSOR_ID = re.compile(r"[0-9a-f]{32}")

IdempotencyKey = Annotated[
    str | None,
    Header(
        alias="Idempotency-Key",
        pattern=r'^(?:"[\x21-\x7e]{1,255}"|[\x21-\x7e]{1,255})$',
        description="Makes a retry of this request answer the shipment it created (200) instead of a new "
        "one; 1-255 visible ASCII characters, optionally a quoted Structured Field string.",
    ),
]


@router.post(
    "",
    **created(ShipmentOut, "A repeat of an Idempotency-Key: the shipment it created", *COMMON, 409),
)
async def create_shipment(
    body: ShipmentCreate,
    request: Request,
    response: Response,
    idempotency_key: IdempotencyKey = None,
) -> ShipmentOut:
    """Open a shipment: a container type, how many containers it may use, and the policy that decides.

    201: created. 200: the Idempotency-Key was used before with the same body (that shipment, now).
    422 idempotency-key-reused: the key was used with another body. 409 open-shipments-quota: the
    tenant has as many open shipments as its quota.
    """
    ctx = context(request)
    shape = shipment_shape(body, ctx.settings)
    c = body.container
    keyed = None if idempotency_key is None else (_idempotency_key(idempotency_key), _fingerprint(body))
    snap = await run_in_threadpool(
        ctx.packer.create,
        ctx.tenant,
        shape.container,
        body.max_containers,
        body.policy,
        body.model,
        body.support,
        body.reference,
        keyed,
        shape.grid,
        None if c is None or _in_cells(shape.grid, c) else (c.length, c.width, c.height),
        shape.types,
        shape.sequence,
    )
    if not snap.created:
        response.status_code = 200
    return shipment_view(snap)


@router.get("", response_model=ShipmentList, responses=problems(400, 401, 422, 503), openapi_extra=BEARER)
async def list_shipments(
    request: Request,
    reference: Annotated[str | None, Query(max_length=256, pattern=PRINTABLE)] = None,
    status: Literal["open", "closed"] | None = None,
    limit: Annotated[int, Query(ge=1, le=MAX_PAGE)] = 50,
    cursor: Annotated[str | None, Query(max_length=200)] = None,
) -> ShipmentList:
    """This tenant's shipments, newest first, `limit` per page; pass `next_cursor` back as `cursor`
    (with the same filters) for the next page."""
    ctx = context(request)
    page = ShipmentPage(
        ctx.tenant,
        reference=reference,
        closed=None if status is None else status == "closed",
        limit=limit + 1,  # one more tells whether a next page exists
        after=None if cursor is None else _decode_cursor(cursor),
    )
    rows = await run_in_threadpool(ctx.packer.list_shipments, page)
    shown = rows[:limit]
    more = len(rows) > limit
    return ShipmentList(
        shipments=[_summary(r) for r in shown], next_cursor=_encode_cursor(shown[-1]) if more else None
    )


@router.get("/{shipment_id}", response_model=ShipmentDetail, responses=problems(401, 404, 503), openapi_extra=BEARER)
async def get_shipment(shipment_id: ShipmentPath, request: Request) -> ShipmentDetail:
    """The shipment and every placement, in seq order."""
    ctx = context(request)
    snap = await run_in_threadpool(ctx.packer.get, ctx.tenant, checked_id(shipment_id))
    return shipment_detail(snap)


@router.post(
    "/{shipment_id}/close",
    response_model=ShipmentOut,
    responses=problems(401, 404, 413, 415, 503),
    openapi_extra=BEARER,
)
async def close_shipment(shipment_id: ShipmentPath, request: Request) -> ShipmentOut:
    """Close the shipment: later placements answer 409 (repeats of placed box_ids still answer)."""
    ctx = context(request)
    snap = await run_in_threadpool(ctx.packer.close, ctx.tenant, checked_id(shipment_id))
    return shipment_view(snap)


@router.delete(
    "/{shipment_id}", status_code=204, response_class=Response, responses=problems(401, 404, 503), openapi_extra=BEARER
)
async def delete_shipment(shipment_id: ShipmentPath, request: Request) -> Response:
    """Delete the shipment and its placement log."""
    ctx = context(request)
    await run_in_threadpool(ctx.packer.delete, ctx.tenant, checked_id(shipment_id))
    return Response(status_code=204)


def _in_cells(grid: Grid, size: Size) -> bool:
    """Whether the container's size is its cells (1 cm cells, whole cm): nothing more to store."""
    return grid.is_centimetre_cells and all(type(v) is int for v in (size.length, size.width, size.height))


def _idempotency_key(value: str) -> str:
    """The key itself: a Structured Field string loses its quotes."""
    return value[1:-1] if len(value) >= 3 and value[0] == value[-1] == '"' else value


_ADDED_DEFAULTS: dict[str, object] = {
    "unit": "cm",
    "resolution": None,
    "max_weight": None,
    "container_types": None,
    "container_sequence": None,
}
"""Fields added after the first contract, with their defaults: left out of a fingerprint while at them, so a
retry across the upgrade of a request that did not send them still matches its key."""


def _fingerprint(body: ShipmentCreate) -> str:
    at_default = {name for name, default in _ADDED_DEFAULTS.items() if getattr(body, name) == default}
    request = body.model_dump(mode="json", exclude=at_default)
    canonical = json.dumps(request, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(canonical.encode()).hexdigest()


def _summary(row: ShipmentRow) -> ShipmentSummary:
    return ShipmentSummary(**shipment_facts(row), closed=row.closed, created_at=row.created_at)


def _encode_cursor(row: ShipmentRow) -> str:
    raw = f"{row.created_at.isoformat(timespec='microseconds')}|{row.id}".encode()
    return base64.urlsafe_b64encode(raw).decode().rstrip("=")


def _decode_cursor(cursor: str) -> tuple[datetime, str]:
    try:
        raw = base64.urlsafe_b64decode(cursor + "=" * (-len(cursor) % 4)).decode()
        moment, _, shipment_id = raw.partition("|")
        created_at = datetime.fromisoformat(moment)
        if created_at.tzinfo is None or not _CURSOR_ID.fullmatch(shipment_id):
            raise ValueError(raw)
    except (binascii.Error, UnicodeDecodeError, ValueError):
        detail = "cursor is not one this service issued (pass next_cursor back as it is)"
        raise Problem(ProblemType.BAD_REQUEST, detail) from None
    return created_at, shipment_id
