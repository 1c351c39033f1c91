"""/v1/shipments/{id}/view-links: a short-lived signed URL that opens the shipment's viewer in a browser."""

from __future__ import annotations

import time
from datetime import UTC, datetime
from urllib.parse import urlencode

from fastapi import APIRouter, Request
from pydantic import BaseModel
from starlette.concurrency import run_in_threadpool

from .deps import BEARER, ShipmentPath, checked_id, context, problems
from .link_signing import link_query

router = APIRouter(prefix="/v1/shipments", tags=["pictures"])


class ViewLinkOut(BaseModel):
    url: str
    """The viewer page's absolute URL, signed: it needs no Authorization header until it expires."""
    expires_at: datetime


@router.post("/{shipment_id}/view-links", status_code=201, response_model=ViewLinkOut,
             responses=problems(401, 404, 413, 415, 503), openapi_extra=BEARER)
async def create_view_link(shipment_id: ShipmentPath, request: Request) -> ViewLinkOut:
    """A signed link to GET /v1/shipments/{id}/view for this tenant, valid PACKING_VIEW_LINK_TTL_S seconds."""
    ctx = context(request)
    shipment_id = checked_id(shipment_id)
    await run_in_threadpool(ctx.packer.get, ctx.tenant, shipment_id)  # 404: unknown, or another tenant's
    expires = int(time.time()) + ctx.settings.view_link_ttl_s
    query = urlencode(link_query(ctx.settings.view_link_key, shipment_id, ctx.tenant, expires))
    url = str(request.url_for("shipment_view", shipment_id=shipment_id)) + "?" + query
    return ViewLinkOut(url=url, expires_at=datetime.fromtimestamp(expires, UTC))
