"""The app factory: `create_app(settings) -> FastAPI`. Wiring only: the HTTP adapter (service/api) over
the application layer (service/packing).

Browser assets (the viewer's script, three.js, Swagger UI, ReDoc) are served from service/static under
/static, without authentication: they hold no tenant data.

At start (lifespan): open the store (an unreachable database does not stop the start: /readyz
says so), load the model registry (one ONNX Runtime session per model), warm the numba kernels in
a background thread (/readyz is 503 until done; requests before that compile on demand), and
warn when no API keys are configured or a vendored browser asset is missing. At stop: close the store.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Any

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi
from fastapi.staticfiles import StaticFiles

from service.api import containers, docs, health, placements, policies, shipments, view_links, views
from service.api.assets import STATIC_DIR, STATIC_URL, missing_vendor_files
from service.api.guard import Guard
from service.api.metrics import Metrics
from service.api.problems import install_handlers
from service.engine import warm_up
from service.packing import Packer
from service.policies import features
from service.policies.models import ModelRegistry
from service.settings import Settings, configure_logging
from service.store import open_store

log = logging.getLogger("service")

VERSION = "1.0.0"


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or Settings()
    metrics = Metrics()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        if settings.open_mode:
            log.warning("PACKING_API_KEYS is not set: open single-tenant mode, every request is accepted")
        missing = missing_vendor_files()
        if missing:
            log.warning("browser assets missing (run service/static/vendor.sh): %s", ", ".join(missing))
        store = open_store(settings.database_url, pool_size=settings.db_pool_size)
        registry = ModelRegistry.load(settings.models_dir, threads=settings.model_threads)
        packer = Packer(store, registry, cache_bytes=settings.state_cache_mb * 1024 * 1024, events=metrics)
        metrics.bind_cache(packer.cache_info)
        app.state.packer = packer
        _start_warm_up(app, with_packman=any(m.ok for m in registry.statuses()))
        log.info("packing service ready to accept requests (store %s)", _redacted(settings.database_url))
        try:
            yield
        finally:
            store.close()

    app = FastAPI(
        title="Packing service",
        version=VERSION,
        description="Online 3D bin packing, box by box: container, position and orientation per box.",
        lifespan=lifespan,
        docs_url=None,  # /docs and /redoc come from service.api.docs, with the service's own assets
        redoc_url=None,
    )
    app.state.settings = settings
    app.state.metrics = metrics
    app.state.kernels_warm = threading.Event()
    app.state.warm_error = None
    install_handlers(app)
    for module in (shipments, placements, containers, views, view_links, policies, health, docs):
        app.include_router(module.router)
    app.mount(STATIC_URL, StaticFiles(directory=STATIC_DIR), name="static")
    app.add_middleware(Guard, settings=settings, metrics=metrics)
    _document_limits(app, settings)
    return app


def app_from_env() -> FastAPI:
    """Factory for `uvicorn --factory` (used by the multi-worker start): settings from the environment."""
    settings = Settings()
    configure_logging(settings.log_level)
    return create_app(settings)


def _start_warm_up(app: FastAPI, with_packman: bool) -> None:
    def run() -> None:
        try:
            warm_up()
            if with_packman:
                features.warm_up()
            app.state.kernels_warm.set()
        except Exception as exc:  # a compile failure must show in /readyz, not kill the process
            log.exception("kernel warm-up failed")
            app.state.warm_error = f"kernel warm-up failed: {exc}"

    threading.Thread(target=run, name="warm-up", daemon=True).start()


def _redacted(url: str) -> str:
    scheme, sep, rest = url.partition("://")
    if "@" in rest:
        rest = "***@" + rest.split("@", 1)[1]
    return scheme + sep + rest


def _document_limits(app: FastAPI, settings: Settings) -> None:
    """Put the configured limits into the OpenAPI schema (they are settings, not static fields)."""

    def openapi() -> dict[str, Any]:
        if app.openapi_schema:
            return app.openapi_schema
        schema = get_openapi(title=app.title, version=app.version, description=app.description, routes=app.routes)
        components = schema.get("components", {}).get("schemas", {})
        for name in ("Size",):
            for side in ("length", "width", "height"):
                prop = components.get(name, {}).get("properties", {}).get(side)
                if prop is not None:
                    prop["maximum"] = settings.max_side
        create = components.get("ShipmentCreate", {}).get("properties", {})
        if "max_containers" in create:
            create["max_containers"]["maximum"] = settings.max_containers
        if "container" in create:
            create["container"]["description"] = (
                f"sides <= {settings.max_side}, length x width <= {settings.max_cells} cells"
            )
        _problem_422(schema)
        app.openapi_schema = schema
        return schema

    app.openapi = openapi  # type: ignore[method-assign]


def _problem_422(schema: dict[str, Any]) -> None:
    """FastAPI documents its 422 as application/json HTTPValidationError; ours is problem+json."""
    problem = {"application/problem+json": {"schema": {"$ref": "#/components/schemas/ProblemOut"}}}
    for operations in schema.get("paths", {}).values():
        for operation in operations.values():
            response = operation.get("responses", {}).get("422")
            if response is not None:
                response["content"] = problem
                response["description"] = "Problem"
    components = schema.get("components", {}).get("schemas", {})
    for name in ("HTTPValidationError", "ValidationError"):
        components.pop(name, None)
