"""The app factory: `create_app(settings) -> FastAPI`. Wiring only: the HTTP adapter (service/api) over
the application layer (service/packing).

Browser assets (the viewer's script, three.js, Swagger UI, ReDoc) are served from service/static under
/static, without authentication: they hold no tenant data.

At start (lifespan): open the store (an unreachable database does not stop the start: /readyz
says so), load the model registry (one ONNX Runtime session per model), warm the numba kernels in
a background thread (/readyz is 503 until done; requests before that compile on demand), and
warn when no API keys are configured or a vendored browser asset is missing, and start the background
purge when PACKING_PURGE_INTERVAL_S and PACKING_RETENTION_DAYS are both set. At stop: stop the purge,
close the store.
"""

from __future__ import annotations

import gc
import logging
import sys
import threading
from collections.abc import AsyncIterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import asynccontextmanager
from datetime import timedelta
from pathlib import Path
from typing import Any

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi
from fastapi.staticfiles import StaticFiles

from service import planning
from service.api import containers, docs, health, placements, policies, shipments, view_links, views
from service.api.assets import STATIC_DIR, STATIC_URL, missing_vendor_files
from service.api.deps import BEARER_SCHEME
from service.api.guard import Guard
from service.api.metrics import Metrics
from service.api.problems import install_handlers
from service.engine import warm_up
from service.packing import Packer, Quotas, StoreUnavailable
from service.policies import features
from service.policies.models import ModelRegistry
from service.settings import Settings, configure_logging
from service.store import PostgresStore, open_store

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
        store = open_store(
            settings.database_url,
            pool_size=settings.db_pool_size,
            pool_timeout_s=settings.db_pool_timeout_s,
            connect_timeout_s=settings.db_connect_timeout_s,
            operation_timeout_s=settings.db_operation_timeout_s,
        )
        registry = ModelRegistry.load(settings.models_dir, threads=settings.model_threads)
        packer = Packer(
            store,
            registry,
            cache_bytes=settings.state_cache_mb * 1024 * 1024,
            events=metrics,
            quotas=quotas_of(settings),
            key_ttl=timedelta(hours=settings.idempotency_key_hours),
        )
        metrics.bind_cache(packer.cache_info)
        app.state.packer = packer
        app.state.placement_pool = ThreadPoolExecutor(settings.placement_threads, thread_name_prefix="placement")
        # plain placements' lane (Settings.placement_lane_threads): one thread for SQLite, whose commit is a
        # local fsync; a few for PostgreSQL, whose commit is a round trip with the GIL free
        lane = settings.placement_lane_threads or (4 if isinstance(store, PostgresStore) else 1)
        app.state.placement_lane = ThreadPoolExecutor(lane, thread_name_prefix="lane")
        _start_warm_up(app, with_packman=any(m.ok for m in registry.statuses()))
        stop_purge = _start_purge(packer, settings)
        log.info("packing service ready to accept requests (store %s)", _redacted(settings.database_url))
        try:
            yield
        finally:
            stop_purge.set()
            # placements in flight finish before the store closes
            app.state.placement_lane.shutdown(wait=True)
            app.state.placement_pool.shutdown(wait=True)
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
    if settings.fast_placements:
        # inside the Guard (added first), which authenticates, checks the content type and limits the body
        app.add_middleware(placements.PlacementFastPath)
    app.add_middleware(Guard, settings=settings, metrics=metrics)
    _document_limits(app, settings)
    return app


def app_from_env() -> FastAPI:
    """Factory for `uvicorn --factory` (used by the multi-worker start): settings from the environment."""
    settings = Settings()
    configure_logging(settings.log_level)
    freeze_after_full_collections()
    return create_app(settings)


def quotas_of(settings: Settings) -> Quotas:
    return Quotas(
        open_shipments=settings.quota_open_shipments,
        placements_per_s=settings.quota_placements_per_s,
        burst=settings.quota_placement_burst,
        boxes_per_order=settings.quota_boxes_per_order,
    )


def purge_command(settings: Settings) -> int:
    """`python -m service purge`: one pass of the retention purge; prints how many; the exit status."""
    if settings.retention_days is None:
        print("packing-service purge: PACKING_RETENTION_DAYS is not set: nothing is ever purged", file=sys.stderr)
        return 2
    store = open_store(
        settings.database_url,
        pool_size=1,
        pool_timeout_s=max(settings.db_pool_timeout_s, 5.0),  # a command, not a request: it may wait
        connect_timeout_s=settings.db_connect_timeout_s,
        operation_timeout_s=max(settings.db_operation_timeout_s, 60.0),  # a purge may run long
    )
    try:
        no_models = ModelRegistry(settings.models_dir or Path("models"), None, {}, {})  # the purge decides nothing
        packer = Packer(store, no_models, cache_bytes=1, key_ttl=timedelta(hours=settings.idempotency_key_hours))
        shipments, keys = packer.purge(timedelta(days=settings.retention_days))
    except StoreUnavailable as exc:
        print(f"packing-service purge: {exc}", file=sys.stderr)
        return 1
    finally:
        store.close()
    print(
        f"purged {shipments} closed shipments older than {settings.retention_days:g} days "
        f"and {keys} expired idempotency keys"
    )
    return 0


def _start_purge(packer: Packer, settings: Settings) -> threading.Event:
    """Every purge_interval_s, purge closed shipments past retention_days (a thread; set the event to stop)."""
    stop = threading.Event()
    interval, days = settings.purge_interval_s, settings.retention_days
    if interval is None or days is None:
        return stop

    def run() -> None:
        while not stop.wait(interval):
            try:
                shipments, keys = packer.purge(timedelta(days=days))
                if shipments or keys:
                    log.info("purged %d closed shipments and %d expired idempotency keys", shipments, keys)
            except Exception:  # the store is down, say: try again next time
                log.exception("background purge failed")

    threading.Thread(target=run, name="purge", daemon=True).start()
    return stop


def _start_warm_up(app: FastAPI, with_packman: bool) -> None:
    def run() -> None:
        try:
            warm_up()
            planning.warm_up()  # the block builder's kernels: forecast's plans, free orders
            if with_packman:
                features.warm_up()
            # what start-up built (modules, schemas, compiled kernels: ~160k objects) lives as long as the
            # process: move it out of the collector's sight, so that a full collection under load
            # traverses only what requests made since (a full pass over it all costs tens of ms)
            gc.freeze()
            app.state.kernels_warm.set()
        except Exception as exc:  # a compile failure must show in /readyz, not kill the process
            log.exception("kernel warm-up failed")
            app.state.warm_error = f"kernel warm-up failed: {exc}"

    threading.Thread(target=run, name="warm-up", daemon=True).start()


def _freeze_survivors(phase: str, info: dict[str, int]) -> None:
    if phase == "stop" and info["generation"] == 2:
        gc.freeze()


def freeze_after_full_collections() -> None:
    """After each full collection, move its survivors out of the collector's sight (gc.freeze), so that the
    next full collection traverses only what was made since, not the whole cache of live shipments.

    Measured under load (8 clients, a growing cache of open shipments): full collections paused every
    thread for 20-58 ms, the service's worst answers. A frozen object is still freed by its reference
    count when the cache drops it (a live shipment's state, log and rows hold no reference cycle: checked
    with the collector off); it is only never examined for cycles again, so a cycle that later turns to
    garbage with a frozen object in it stays. For a server process (`python -m service` and each worker of
    app_from_env), which holds one app for its life; not for a process that builds app after app (tests),
    whose dropped apps are such cycles. Installed once per process."""
    if _freeze_survivors not in gc.callbacks:
        gc.callbacks.append(_freeze_survivors)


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
        # The side limit bounds cells, so it is no schema maximum of a size in the shipment's unit
        # (1200 mm at 10 mm cells is 120 cells): it is stated where sizes are described.
        size = components.get("Size", {})
        if size:
            size["description"] = (
                f"{size.get('description', '')} Each side is at most {settings.max_side} grid cells "
                "(a box's side / resolution rounded up, a container's rounded down)."
            ).strip()
        create = components.get("ShipmentCreate", {}).get("properties", {})
        if "max_containers" in create:
            create["max_containers"]["maximum"] = settings.max_containers
        if "container" in create:
            create["container"]["description"] = (
                f"in `unit`; sides <= {settings.max_side} cells, length x width <= {settings.max_cells} cells"
            )
        _problem_422(schema)
        _bearer_auth(schema)
        _links(schema)
        if settings.open_mode:
            _optional_auth(schema)
        app.openapi_schema = schema
        return schema

    app.openapi = openapi  # type: ignore[method-assign]


def _bearer_auth(schema: dict[str, Any]) -> None:
    """The HTTPBearer scheme the /v1 operations name (BEARER): the Guard middleware checks the key."""
    schemes = schema.setdefault("components", {}).setdefault("securitySchemes", {})
    schemes.setdefault("HTTPBearer", dict(BEARER_SCHEME))


def _links(schema: dict[str, Any]) -> None:
    """OpenAPI links from a created shipment (201 and the idempotent 200) to every operation on it."""
    paths = schema.get("paths", {})
    create = paths.get("/v1/shipments", {}).get("post")
    if create is None:
        return
    links = {}
    for path, operations in paths.items():
        if not path.startswith("/v1/shipments/{shipment_id}"):
            continue
        for operation in operations.values():
            name = operation["operationId"]
            links[name] = {"operationId": name, "parameters": {"shipment_id": "$response.body#/id"}}
    for status in ("200", "201"):
        if status in create.get("responses", {}):
            create["responses"][status]["links"] = links


def _optional_auth(schema: dict[str, Any]) -> None:
    """Open mode (no PACKING_API_KEYS): the bearer scheme stays documented but no operation needs it."""
    for operations in schema.get("paths", {}).values():
        for operation in operations.values():
            if "security" in operation:
                operation["security"] = [*operation["security"], {}]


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
