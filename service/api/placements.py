"""/v1/shipments/{id}/placements: place one box (idempotent on box_id)."""

from __future__ import annotations

from fastapi import APIRouter, Response
from starlette.concurrency import run_in_threadpool

from .deps import COMMON, PackerDep, SettingsDep, ShipmentId, Tenant, placement_view, problems
from .limits import check_box
from .schemas import PlacementCreate, PlacementOut

router = APIRouter(prefix="/v1/shipments", tags=["placements"])


@router.post(
    "/{shipment_id}/placements",
    status_code=201,
    response_model=PlacementOut,
    responses={
        200: {"model": PlacementOut, "description": "This box_id was already placed with this box: the same answer"},
        **problems(*COMMON, 404, 409),
    },
)
async def place_box(
    shipment_id: ShipmentId,
    body: PlacementCreate,
    response: Response,
    tenant: Tenant,
    packer: PackerDep,
    settings: SettingsDep,
) -> PlacementOut:
    """Decide where the box goes, commit it to the shipment's log, answer with the placement.

    201: placed now. 200: this box_id was placed before with the same size and vertical (the
    stored answer). 409: box_id used with another box, or the shipment is closed. 422 with type
    ending `no-feasible-position`: nothing fits and max_containers is reached (nothing changed).
    """
    check_box(body.size, settings)
    result = await run_in_threadpool(packer.place, tenant, shipment_id, body.box_id, body.box())
    if not result.created:
        response.status_code = 200
    return placement_view(result.row)
