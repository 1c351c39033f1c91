"""Probes and metrics: /livez (the process answers), /readyz (it can serve), /metrics.

/readyz is 200 only when the store answers a ping, the numba kernels are compiled (warm-up runs
in a background thread at start) and every registered model loaded; otherwise 503 problem+json
(type not-ready) carrying the same "checks", "reasons", "models" members. A registry
with no models at all is ready (the heuristics serve; "packman" answers 422 until a model is
registered).
"""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Request, Response
from starlette.concurrency import run_in_threadpool

from service.store import StoreError

from .deps import problems
from .problems import Problem, ProblemType
from .schemas import Health, ModelInfo

router = APIRouter(tags=["health"])


def _text(value: Any) -> str | None:
    return None if value is None else str(value)


def model_infos(packer: Any) -> list[ModelInfo]:
    out = []
    for status in packer.registry.statuses():
        info = status.public()
        out.append(
            ModelInfo(
                id=str(info["id"]),
                ok=bool(info["ok"]),
                error=_text(info.get("error")),
                sha256=_text(info.get("sha256")),
                version=_text(info.get("version")),
                created=_text(info.get("created")),
            )
        )
    return out


@router.get("/livez", response_model=Health)
async def livez() -> Health:
    """The process is up and its event loop answers."""
    return Health(status="ok", checks={"process": True}, reasons={}, models=[])


@router.get("/readyz", response_model=Health, responses=problems(503))
async def readyz(request: Request) -> Health:
    """Store reachable, kernels warm, models loaded."""
    packer = request.app.state.packer
    reasons: dict[str, str] = {}
    try:
        await run_in_threadpool(packer.store.ping)
        store_ok = True
    except StoreError as exc:
        store_ok = False
        reasons["store"] = str(exc) or type(exc).__name__
    warm = request.app.state.kernels_warm.is_set()
    if not warm:
        reasons["kernels"] = request.app.state.warm_error or "numba kernels are still compiling"
    models_ok = packer.registry.ready
    if not models_ok:
        reasons["models"] = "; ".join(f"{s.id}: {s.error}" for s in packer.registry.statuses() if not s.ok)
    checks = {"store": store_ok, "kernels": warm, "models": models_ok}
    models = model_infos(packer)
    if all(checks.values()):
        return Health(status="ok", checks=checks, reasons=reasons, models=models)
    # not ready is an error answer like any other: problem+json, the checks as extension members
    # ("status" stays the problem's HTTP status)
    extra = {"checks": checks, "reasons": reasons, "models": [m.model_dump(mode="json") for m in models]}
    raise Problem(ProblemType.NOT_READY, "; ".join(f"{k}: {v}" for k, v in reasons.items()), extra=extra)


@router.get("/metrics", response_class=Response)
async def metrics(request: Request) -> Response:
    """Prometheus text exposition."""
    body: bytes = request.app.state.metrics.render()
    return Response(body, media_type="text/plain; version=0.0.4; charset=utf-8")
