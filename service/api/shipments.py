"""/v1/shipments: create, read (with the placement log), close, delete."""

from __future__ import annotations

from fastapi import APIRouter, Response
from starlette.concurrency import run_in_threadpool

from service.engine import ContainerSpec

from .deps import COMMON, PackerDep, SettingsDep, ShipmentId, Tenant, problems, shipment_detail, shipment_view
from .limits import check_shipment
from .schemas import ShipmentCreate, ShipmentDetail, ShipmentOut

router = APIRouter(prefix="/v1/shipments", tags=["shipments"])


@router.post("", status_code=201, response_model=ShipmentOut, responses=problems(*COMMON))
async def create_shipment(
    body: ShipmentCreate, tenant: Tenant, packer: PackerDep, settings: SettingsDep
) -> ShipmentOut:
    """Open a shipment: a container type, how many containers it may use, and the policy that decides."""
    check_shipment(body, settings)
    c = body.container
    container = ContainerSpec(c.length, c.width, c.height)
    snap = await run_in_threadpool(
        packer.create, tenant, container, body.max_containers, body.policy, body.model, body.support, body.reference
    )
    return shipment_view(snap)


@router.get("/{shipment_id}", response_model=ShipmentDetail, responses=problems(401, 404, 503))
async def get_shipment(shipment_id: ShipmentId, tenant: Tenant, packer: PackerDep) -> ShipmentDetail:
    """The shipment and every placement, in seq order."""
    snap = await run_in_threadpool(packer.get, tenant, shipment_id)
    return shipment_detail(snap)


@router.post("/{shipment_id}/close", response_model=ShipmentOut, responses=problems(401, 404, 413, 415, 503))
async def close_shipment(shipment_id: ShipmentId, tenant: Tenant, packer: PackerDep) -> ShipmentOut:
    """Close the shipment: later placements answer 409 (repeats of placed box_ids still answer)."""
    snap = await run_in_threadpool(packer.close, tenant, shipment_id)
    return shipment_view(snap)


@router.delete("/{shipment_id}", status_code=204, response_class=Response, responses=problems(401, 404, 503))
async def delete_shipment(shipment_id: ShipmentId, tenant: Tenant, packer: PackerDep) -> Response:
    """Delete the shipment and its placement log."""
    await run_in_threadpool(packer.delete, tenant, shipment_id)
    return Response(status_code=204)
