"""What the routers share: the request's context (tenant, Packer, settings), path ids, response views.

No FastAPI dependencies on purpose: FastAPI 0.16x resolves each dependency per request through a
cache key built with inspect.unwrap, which cost more CPU than a placement's decision (profiled with
py-spy under load: solve_dependencies ~18 % of the server's Python time, for four dependencies).
Routes take the Request and read their context from it (the Guard middleware has authenticated
the tenant); the bearer security scheme the HTTPBearer dependency used to document is named by each
route (`openapi_extra=BEARER`, `created(...)`) and defined by service.app.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Annotated, Any

from fastapi import Depends, Path, Query, Request
from pydantic import BaseModel
from starlette.types import Scope

from service.engine import Grid
from service.engine.units import plain
from service.packing import Packer, Snapshot
from service.settings import Settings
from service.store import PlacementRow, ShipmentRow

from .guard import TENANT_KEY
from .problems import Problem, ProblemType
from .schemas import (
    Cells,
    ContainerLoadOut,
    ContainerTypeOut,
    InUnit,
    PlacementOut,
    Point,
    Point3,
    PointInUnit,
    ShipmentDetail,
    ShipmentOut,
    Size,
)

BEARER_SCHEME = {
    "type": "http",
    "description": "An API key from PACKING_API_KEYS (unneeded in open mode)",
    "scheme": "bearer",
}
"""components.securitySchemes.HTTPBearer of the OpenAPI document (service.app adds it)."""
BEARER: dict[str, Any] = {"security": [{"HTTPBearer": []}]}
"""`openapi_extra` of every route the Guard authenticates by bearer key: the operation names the scheme."""
_SHIPMENT_ID = re.compile(r"[0-9a-f]{32}")


@dataclass(frozen=True)
class Context:
    tenant: str
    """The tenant the Guard middleware authenticated."""
    packer: Packer
    settings: Settings


def context(request: Request) -> Context:
    return scope_context(request.scope)


def scope_context(scope: Scope) -> Context:
    """The context of an ASGI request scope (the Guard has put its tenant there)."""
    state = scope["app"].state
    return Context(scope[TENANT_KEY], state.packer, state.settings)


ShipmentPath = Annotated[str, Path(description="Shipment id (32 hex digits)")]


def checked_id(shipment_id: str) -> str:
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


SignedLink = Annotated[None, Depends(signed_link)]
"""The one FastAPI dependency left: it only puts the link's query in the pictures' OpenAPI operations
(those routes are not on the placement path, so its per-request cost does not matter)."""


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


def created(model: type[BaseModel], repeat: str, *statuses: int) -> dict[str, Any]:
    """Route arguments of a POST that answers 201 when it creates and 200 `repeat` when it answers a retry."""
    return {
        "status_code": 201,
        "response_model": model,
        "responses": {200: {"model": model, "description": repeat}, **problems(*statuses)},
        "openapi_extra": BEARER,
    }


def placement_view(row: PlacementRow, grid: Grid, type_names: tuple[str, ...] = ()) -> PlacementOut:
    """The placement in cells and, by `grid` (the shipment's), in its unit; `type_names`: the shipment's
    container types, by position (none with one type)."""
    p = row.placement
    kind = None if row.container_type is None or not type_names else type_names[row.container_type]
    position = Point(x=p.x, y=p.y, z=p.z)
    extent = Point(x=p.dx, y=p.dy, z=p.dz)
    m = grid.measure
    if grid.is_centimetre_cells:  # the same numbers: no arithmetic
        in_unit = InUnit(unit=grid.unit, position=PointInUnit(x=p.x, y=p.y, z=p.z),
                         extent=PointInUnit(x=p.dx, y=p.dy, z=p.dz))
    else:
        in_unit = InUnit(
            unit=grid.unit,
            position=PointInUnit(x=m(p.x), y=m(p.y), z=m(p.z)),
            extent=PointInUnit(x=m(p.dx), y=m(p.dy), z=m(p.dz)),
        )
    return PlacementOut(
        box_id=row.box_id,
        seq=row.seq,
        container=p.container,
        position=position,
        extent=extent,
        orientation=p.orientation,
        score=p.score,
        in_unit=in_unit,
        container_type=kind,
    )


def _shipment_fields(snap: Snapshot) -> dict[str, Any]:
    return {
        **shipment_facts(snap.row),
        "containers_used": snap.containers_used,
        "boxes_placed": snap.boxes_placed,
        "fill": snap.fill,
        "closed": snap.row.closed,
        "created_at": snap.row.created_at,
        "loads": [
            ContainerLoadOut(
                container=c,
                weight=load.weight,
                centre_of_gravity=None if load.centre_of_gravity is None else Point3(
                    x=load.centre_of_gravity[0], y=load.centre_of_gravity[1], z=load.centre_of_gravity[2]
                ),
            )
            for c, load in enumerate(snap.loads)
        ],
        "container_kinds": [snap.row.types[k].name for k in snap.kinds],
        "cost": snap.cost,
    }


def type_fields(row: ShipmentRow) -> dict[str, Any]:
    """container_types and container_sequence of a shipment's answer (empty with one type)."""
    m = row.grid.measure
    return {
        "container_types": [
            ContainerTypeOut(name=t.name, length=m(t.length), width=m(t.width), height=m(t.height),
                             cells=Cells(length=t.length, width=t.width, height=t.height), max_weight=t.max_weight,
                             cost=t.cost)
            for t in row.types
        ],
        "container_sequence": [row.types[t].name for t in row.sequence],
    }


def shipment_facts(row: ShipmentRow) -> dict[str, Any]:
    """What a shipment is (a listing's and a full answer's common fields)."""
    c, grid = row.container, row.grid
    length, width, height = row.container_in_unit
    return {
        "id": row.id,
        "reference": row.reference,
        "container": Size(length=length, width=width, height=height),
        "unit": grid.unit,
        "resolution": plain(grid.resolution),
        "container_cells": Cells(length=c.length, width=c.width, height=c.height),
        "max_weight": c.max_weight,
        **type_fields(row),
        "max_containers": row.max_containers,
        "policy": row.policy,
        "model": row.model,
        "support": row.support,
    }


def shipment_view(snap: Snapshot) -> ShipmentOut:
    return ShipmentOut(**_shipment_fields(snap))


def shipment_detail(snap: Snapshot) -> ShipmentDetail:
    grid, names = snap.row.grid, tuple(t.name for t in snap.row.types)
    placements = [placement_view(r, grid, names) for r in snap.placements]
    return ShipmentDetail(**_shipment_fields(snap), placements=placements)
