"""/v1/shipments/{id}/containers/{c}/render.svg: the isometric drawing of one container (service.render).

A bearer key or a signed viewer link (see link_signing) authenticates it, so the viewer page can link to it.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Path, Query, Request, Response
from starlette.concurrency import run_in_threadpool

from .deps import BEARER, ShipmentPath, SignedLink, checked_id, context, problems
from .pictures import container_svg

router = APIRouter(prefix="/v1/shipments", tags=["pictures"])


class SvgResponse(Response):
    media_type = "image/svg+xml"


@router.get(
    "/{shipment_id}/containers/{container}/render.svg",
    response_class=SvgResponse,
    responses={
        200: {"content": {"image/svg+xml": {"schema": {"type": "string"}}}, "description": "SVG document"},
        **problems(401, 403, 404, 422, 503),
    },
    openapi_extra=BEARER,
)
async def render_container(
    shipment_id: ShipmentPath,
    container: Annotated[int, Path(ge=0, description="Container index, from 0, as in placements")],
    request: Request,
    _link: SignedLink,
    upto: Annotated[
        int | None, Query(ge=0, description="Draw the state after the shipment's first `upto` placements")
    ] = None,
) -> SvgResponse:
    """An isometric drawing of one container: its boxes coloured, each with its seq number, its sides."""
    ctx = context(request)
    snap = await run_in_threadpool(ctx.packer.get, ctx.tenant, checked_id(shipment_id))
    svg = await run_in_threadpool(container_svg, snap, container, upto)
    return SvgResponse(svg)
