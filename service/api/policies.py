"""/v1/policies: the policies a shipment may name, and the PackMan model versions loaded."""

from __future__ import annotations

from fastapi import APIRouter, Request
from starlette.concurrency import run_in_threadpool

from .deps import BEARER, context, problems
from .health import model_infos
from .schemas import PoliciesOut, PolicyInfo

router = APIRouter(prefix="/v1", tags=["policies"])


@router.get("/policies", response_model=PoliciesOut, responses=problems(401), openapi_extra=BEARER)
async def list_policies(request: Request) -> PoliciesOut:
    """Every policy name with whether it can serve now; model versions with their load status."""
    packer = context(request).packer
    statuses = await run_in_threadpool(packer.policies.statuses)
    return PoliciesOut(
        policies=[PolicyInfo(name=name, available=ok, detail=why) for name, ok, why in statuses],
        default_model=packer.registry.default,
        models=model_infos(packer),
    )
