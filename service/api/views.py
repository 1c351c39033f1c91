"""/v1/shipments/{id}/view: the 3D viewer page of a shipment (three.js, served from /static/vendor/).

The page carries the shipment's placements as JSON (viewer_model: positions, extents, orientations and
the colours of service.render, so the boxes look as in the SVG) and draws them with /static/viewer.js.
A bearer key or a signed link from POST …/view-links authenticates it.
"""

from __future__ import annotations

import html
import json
import re
from functools import cache
from pathlib import Path

from fastapi import APIRouter, Request
from starlette.concurrency import run_in_threadpool
from starlette.responses import HTMLResponse

from .assets import STATIC_URL, vendor_url
from .deps import BEARER, ShipmentPath, SignedLink, checked_id, context, problems
from .pictures import viewer_model

router = APIRouter(prefix="/v1/shipments", tags=["pictures"])
_PLACEHOLDER = re.compile(r"\{\{(\w+)\}\}")
TEMPLATE = Path(__file__).with_name("templates") / "view.html"


@cache
def _template() -> str:
    return TEMPLATE.read_text()


def _script_json(value: object) -> str:
    """JSON safe inside <script>: no "<" can close the element early."""
    return json.dumps(value, ensure_ascii=False).replace("<", "\\u003c")


@router.get(
    "/{shipment_id}/view",
    response_class=HTMLResponse,
    name="shipment_view",
    responses={200: {"content": {"text/html": {"schema": {"type": "string"}}}, "description": "HTML page"},
               **problems(401, 403, 404, 503)},
    openapi_extra=BEARER,
)
async def shipment_view(shipment_id: ShipmentPath, request: Request, _link: SignedLink) -> HTMLResponse:
    """The shipment's containers in 3D, side by side, stepping through the loading order box by box."""
    ctx = context(request)
    snap = await run_in_threadpool(ctx.packer.get, ctx.tenant, checked_id(shipment_id))
    imports = {"imports": {"three": vendor_url("three/three.module.js"), "three/addons/": vendor_url("three/addons/")}}
    fields = {
        "title": html.escape(f"Shipment {snap.row.reference or snap.row.id}"),
        "static": STATIC_URL,
        "importmap": _script_json(imports),
        "shipment": _script_json(viewer_model(snap)),
    }
    # one pass, so that a value holding "{{...}}" (a reference is the client's text) is never expanded
    page = _PLACEHOLDER.sub(lambda m: fields[m.group(1)], _template())
    return HTMLResponse(page, headers={"Cache-Control": "no-store"})
