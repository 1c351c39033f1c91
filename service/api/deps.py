"""Dependencies shared by the routers: the tenant, the Packer, path ids, and response views.

The dependencies are `async def` although they do not await: FastAPI runs a plain `def`
dependency in the thread pool, and four thread hops per request cost more than the request's work.
"""

from __future__ import annotations

import re
from typing import Annotated, Any

from fastapi import Depends, Path, Query, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from pydantic import BaseModel

from service.packing import Packer, Snapshot
from service.settings import Settings
from service.store import PlacementRow

from .guard import TENANT_KEY
from .problems import Problem, ProblemType
from .schemas import PlacementOut, Point, ShipmentDetail, ShipmentOut, Size

_bearer = HTTPBearer(auto_error=False, description="An API key from PACKING_API_KEYS (unneeded in open mode)")
_SHIPMENT_ID = re.compile(r"[0-9a-f]{32}")


async def tenant(request: Request, _: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)]) -> str:
    """The tenant the Guard middleware authenticated (the HTTPBearer dependency only documents it)."""
    value: str = request.scope[TENANT_KEY]
    return value


async def packer(request: Request) -> Packer:
    value: Packer = request.app.state.packer
    return value


async def settings(request: Request) -> Settings:
    value: Settings = request.app.state.settings
    return value


async def shipment_id(shipment_id: Annotated[str, Path(description="Shipment id (32 hex digits)")]) -> str:
    """Ids are uuid4 hex; anything else cannot exist, so it is a 404 without touching the store."""
    if not _SHIPMENT_ID.fullmatch(shipment_id):
        raise Problem(ProblemType.NOT_FOUND, "no such shipment: ids are 32 lowercase hex digits")
    return shipment_id


async def signed_link(
    link_tenant: Annotated[str | None, Query(alias="tenant", description="Signed link: its tenant")] = None,
    expires: Annotated[str | None, Query(description="Signed link: its expiry, unix seconds")] = None,
    signature: Annotated[str | None, Query(description="Signed link: HMAC-SHA256, hex")] = None,
) -> None:
    """Documents the query of a link from POST …/view-links, which stands in for the bearer key on the
    pictures' GET routes; the Guard checks it before routing (see link_signing)."""


Tenant = Annotated[str, Depends(tenant)]
SignedLink = Annotated[None, Depends(signed_link)]
PackerDep = Annotated[Packer, Depends(packer)]
SettingsDep = Annotated[Settings, Depends(settings)]
ShipmentId = Annotated[str, Depends(shipment_id)]


class ProblemOut(BaseModel):
    """RFC 9457 problem details (application/problem+json)."""

    type: str
    title: str
    status: int
    detail: str


def problems(*statuses: int) -> dict[int | str, dict[str, Any]]:
    """OpenAPI `responses` entries for the problem statuses a route can answer."""
    out: dict[int | str, dict[str, Any]] = {}
    for status in statuses:
        out[status] = {"model": ProblemOut, "content": {"application/problem+json": {}}, "description": "Problem"}
    return out


COMMON = (400, 401, 413, 415, 422, 503)


def placement_view(row: PlacementRow) -> PlacementOut:
    p = row.placement
    return PlacementOut(
        box_id=row.box_id,
        seq=row.seq,
        container=p.container,
        position=Point(x=p.x, y=p.y, z=p.z),
        extent=Point(x=p.dx, y=p.dy, z=p.dz),
        orientation=p.orientation,
        score=p.score,
    )


def _shipment_fields(snap: Snapshot) -> dict[str, Any]:
    row = snap.row
    return {
        "id": row.id,
        "reference": row.reference,
        "container": Size(length=row.container.length, width=row.container.width, height=row.container.height),
        "max_containers": row.max_containers,
        "policy": row.policy,
        "model": row.model,
        "support": row.support,
        "containers_used": snap.containers_used,
        "boxes_placed": snap.boxes_placed,
        "fill": snap.fill,
        "closed": row.closed,
        "created_at": row.created_at,
    }


def shipment_view(snap: Snapshot) -> ShipmentOut:
    return ShipmentOut(**_shipment_fields(snap))


def shipment_detail(snap: Snapshot) -> ShipmentDetail:
    return ShipmentDetail(**_shipment_fields(snap), placements=[placement_view(r) for r in snap.placements])
