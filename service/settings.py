"""Service settings: one pydantic `Settings`, read from environment variables prefixed PACKING_.

Decisions where the issue is silent:
- PACKING_DATABASE_URL defaults to `sqlite:///packing.db`, a file in the working directory the
  service is started from (the store resolves relative sqlite paths against it).
- PACKING_API_KEYS is "key:tenant" pairs separated by commas; whitespace around keys and tenants is
  dropped. A malformed value (no colon, empty key or tenant, one key given twice) stops the service
  at start with a clear error rather than silently opening it up. Unset or empty: open single-tenant
  mode, every request belongs to tenant `OPEN_TENANT`, and a warning is logged at start.
- The limits are settings too (PACKING_MAX_BODY_BYTES, PACKING_MAX_SIDE, PACKING_MAX_CELLS,
  PACKING_MAX_CONTAINERS); box sides share the container side limit (a longer box fits no container).
- PACKING_VIEW_LINK_SECRET is the HMAC-SHA256 key of the viewer's signed links. Unset, each process
  draws a random one at start (`secrets.token_hex(32)`): links then work until that process stops,
  and `python -m service` hands one drawn key to all its PACKING_WORKERS so that any worker accepts
  them. Several replicas (or restarts that must keep links valid) must set it to one shared value.
  PACKING_VIEW_LINK_TTL_S (default 900 s) is how long a link stays valid.
- PACKING_STATE_CACHE_MB bounds the in-process cache of live heightmaps (a 2000 x 2000 container
  is 16 MB of int32); least recently used shipments are dropped and rebuilt from the log on demand.
"""

from __future__ import annotations

import logging
import secrets
from functools import cached_property
from pathlib import Path

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

OPEN_TENANT = "default"
"""The tenant every request belongs to when no API keys are configured."""


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="PACKING_", extra="ignore", frozen=True)

    host: str = "127.0.0.1"
    """Address uvicorn binds."""
    port: int = Field(default=8000, ge=0, le=65535)
    """TCP port (0: any free port, useful in tests)."""
    workers: int = Field(default=1, ge=1, le=64)
    """uvicorn worker processes; each keeps its own cache and coordinates through the database."""
    database_url: str = "sqlite:///packing.db"
    """`sqlite:///path.db` or `postgresql://user@host:port/db` (see service/store)."""
    db_pool_size: int = Field(default=8, ge=1, le=256)
    """PostgreSQL connection pool size per process."""
    db_pool_timeout_s: float = Field(default=0.5, gt=0, le=60)
    """PostgreSQL: the longest a request waits for a pooled connection; while the server is down every
    store call fails (503 with Retry-After) within this. A URL's `pool_timeout` overrides it."""
    db_connect_timeout_s: int = Field(default=2, ge=1, le=60)
    """PostgreSQL: libpq connect_timeout of the pool's background (re)connects (requests never wait on
    a connect of their own, only up to db_pool_timeout_s for the pool). A URL's `connect_timeout` wins."""
    db_operation_timeout_s: float = Field(default=5.0, gt=0, le=600)
    """PostgreSQL: a store call still waiting this long after it took its connection has the connection
    cut (a server that went silent: a partition dropping packets, a frozen host) and fails with 503.
    Longer than any healthy call, a 5,000-box order's commit included."""
    api_keys: str | None = None
    """"key1:tenant-a,key2:tenant-b"; unset or empty: open single-tenant mode."""
    models_dir: Path | None = None
    """Folder holding models/registry.json; default: the repository's models/."""
    model_threads: int = Field(default=1, ge=1, le=64)
    """ONNX Runtime intra-op threads per model session."""
    max_body_bytes: int = Field(default=64 * 1024, ge=256)
    """Largest request body accepted (413 above it), bytes; POST .../orders has its own limit."""
    max_order_body_bytes: int = Field(default=2 * 1024 * 1024, ge=256)
    """Largest body of POST /v1/shipments/{id}/orders (5000 boxes with long box_ids fit), bytes."""
    max_side: int = Field(default=2000, ge=1)
    """Largest container (and box) side, grid cells."""
    max_cells: int = Field(default=4_000_000, ge=1)
    """Largest container footprint length x width, cells."""
    max_containers: int = Field(default=64, ge=1)
    """Largest max_containers a shipment may ask for."""
    state_cache_mb: int = Field(default=512, ge=1)
    """Budget of the live-state cache, MiB of heightmaps."""
    idempotency_key_hours: float = Field(default=24.0, ge=1)
    """How long an Idempotency-Key of POST /v1/shipments answers its shipment (kept in the store)."""
    retention_days: float | None = Field(default=None, gt=0)
    """Closed shipments older than this (created and last placed before) are purged by
    `python -m service purge` or the background purge; unset: kept forever."""
    purge_interval_s: float | None = Field(default=None, gt=0)
    """Run the purge in every service process this often (needs retention_days); unset: only the command."""
    quota_open_shipments: int | None = Field(default=None, ge=1)
    """Most open shipments per tenant (409 open-shipments-quota above it); unset: no limit."""
    quota_placements_per_s: float | None = Field(default=None, gt=0)
    """Placements per second per tenant, a token bucket in the store (429 rate-limited with
    Retry-After); an order takes one per box. Unset: no limit."""
    quota_placement_burst: float | None = Field(default=None, ge=1)
    """The bucket's size; unset: max(1, quota_placements_per_s)."""
    quota_boxes_per_order: int | None = Field(default=None, ge=1)
    """Most boxes per POST .../orders (422 order-quota above it); unset: only the 5000 of the contract."""
    view_link_secret: str | None = Field(default=None, min_length=16)
    """HMAC key of the viewer's signed links; unset: a random key per process (see the module)."""
    view_link_ttl_s: int = Field(default=900, ge=10, le=7 * 24 * 3600)
    """How long a signed viewer link stays valid, seconds."""
    fast_placements: bool = True
    """Serve POST .../placements by its ASGI fast path (service.api.placements); false: by the FastAPI
    route alone (the same answers, more server CPU per placement)."""
    placement_threads: int = Field(default=16, ge=1, le=256)
    """Threads of the fast path's pool for placements that look ahead (`upcoming` boxes: roll-outs, up
    to tens of ms each), decided and committed at once (concurrent appends share one SQLite commit)."""
    placement_lane_threads: int | None = Field(default=None, ge=1, le=256)
    """Threads that decide and commit the fast path's plain placements (no `upcoming`); by default 1 on
    SQLite and 4 on PostgreSQL (service.app, by the store opened). The decisions hold the GIL, so more threads decide no
    faster, and each thread more that is runnable at once hands the GIL over at every blocking call: 8
    concurrent clients on SQLite cost 25 context switches and 0.60 ms of server CPU a placement with 16
    threads, 3 and 0.48 ms with one. A PostgreSQL commit is a round trip with the GIL free, which a few
    threads overlap (8 clients: 1,350 placements/s with one thread, 1,606 with two, 1,721 with four).
    So a worker process decides its plain placements about in arrival order (one that takes long, such
    as a cold shipment's log replay, delays those behind it); more processes (PACKING_WORKERS) use more
    cores."""

    access_log: bool = False
    """uvicorn access log (off by default: one line per placement is a lot of I/O)."""
    log_level: str = "info"
    """Python logging level for the service and uvicorn."""

    @field_validator("api_keys")
    @classmethod
    def _keys_parse(cls, value: str | None) -> str | None:
        parse_api_keys(value)  # raises ValueError with a clear message
        return value

    @cached_property
    def tenants_by_key(self) -> dict[str, str]:
        """API key -> tenant; empty in open single-tenant mode."""
        return parse_api_keys(self.api_keys)

    @property
    def open_mode(self) -> bool:
        return not self.tenants_by_key

    @cached_property
    def view_link_key(self) -> bytes:
        """The key that signs viewer links: PACKING_VIEW_LINK_SECRET, else one drawn for this Settings object."""
        return (self.view_link_secret or secrets.token_hex(32)).encode()


def parse_api_keys(value: str | None) -> dict[str, str]:
    """Parse "key1:tenant-a,key2:tenant-b" into {key: tenant}; raise ValueError on a malformed value."""
    result: dict[str, str] = {}
    if value is None or not value.strip():
        return result
    for n, item in enumerate(value.split(","), start=1):
        if not item.strip():
            continue
        key, sep, tenant = item.partition(":")
        key, tenant = key.strip(), tenant.strip()
        if not sep or not key or not tenant:
            raise ValueError(f"PACKING_API_KEYS entry {n} must look like key:tenant")
        if key in result:
            raise ValueError(f"PACKING_API_KEYS entry {n} repeats a key")
        result[key] = tenant
    return result


def configure_logging(level: str) -> None:
    """Root logging for the process at PACKING_LOG_LEVEL (an unknown name means info)."""
    logging.basicConfig(
        level=getattr(logging, level.upper(), logging.INFO),
        format="%(asctime)s %(levelname)s %(name)s [%(process)d] %(message)s",
    )
