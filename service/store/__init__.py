"""The state store: shipments and their append-only placement logs, in SQLite or PostgreSQL.

The application layer keeps each shipment's heightmaps in memory as a cache and rebuilds them by
replaying the log (placements(shipment_id) in seq order), so the log holds everything a replay needs.
A row is written once and never updated; closing a shipment flips one flag on the shipment row;
deleting a shipment removes it and its log.

- rows.py: ShipmentRow, PlacementRow (validated on construction), check_next_seq; IdempotencyKey
  (a creation's key and request fingerprint), ShipmentPage (the filters and cursor of a listing).
- errors.py: StoreError and the ConflictError family.
- base.py: the Store protocol and the semantics both backends share.
- sqlite.py / postgres.py: the backends; columns.py: the tables they share, described once.

open_store(url) picks the backend from the URL scheme:
  sqlite:///relative/path.db, sqlite:////absolute/path.db          -> SqliteStore
  postgresql://user@host:port/db[?schema=NAME&pool_timeout=S&libpq-params...]
                                                                   -> PostgresStore (postgres:// too)
Anything else, or a malformed URL, raises ValueError. The schema is created if missing (idempotent,
safe when several processes start at once). An unreachable database does not make open_store fail:
the schema is created on the first call that reaches it, and until then calls raise StoreError.
"""

from __future__ import annotations

import logging

from .base import Store
from .errors import (
    BoxIdConflict,
    ConflictError,
    IdempotencyKeyConflict,
    QuotaReached,
    SeqConflict,
    ShipmentClosed,
    StoreError,
)
from .postgres import CONNECT_TIMEOUT_S, OPERATION_TIMEOUT_S, POOL_TIMEOUT_S, PostgresStore, postgres_target
from .rows import IdempotencyKey, PlacementRow, ShipmentPage, ShipmentRow
from .sqlite import SqliteStore, sqlite_path

__all__ = [
    "BoxIdConflict",
    "ConflictError",
    "IdempotencyKey",
    "IdempotencyKeyConflict",
    "PlacementRow",
    "PostgresStore",
    "QuotaReached",
    "SeqConflict",
    "ShipmentClosed",
    "ShipmentPage",
    "ShipmentRow",
    "SqliteStore",
    "Store",
    "StoreError",
    "open_store",
]

log = logging.getLogger(__name__)


def open_store(
    url: str,
    pool_size: int = 8,
    pool_timeout_s: float = POOL_TIMEOUT_S,
    connect_timeout_s: int = CONNECT_TIMEOUT_S,
    operation_timeout_s: float = OPERATION_TIMEOUT_S,
) -> Store:
    """The store behind `url`, with at most pool_size connections. ValueError for a bad URL.

    PostgreSQL: a call waits at most pool_timeout_s for a connection (the URL's `pool_timeout` wins),
    so while the server is down every call fails within that; connect_timeout_s bounds each background
    connect (the URL's libpq `connect_timeout` wins); a call that holds its connection past
    operation_timeout_s has it cut (a silent network), and fails."""
    if not isinstance(url, str):
        raise ValueError(f"store URL must be a string, got {url!r}")
    store: SqliteStore | PostgresStore
    if url.startswith("sqlite:"):
        store = SqliteStore(sqlite_path(url), pool_size=pool_size)
    elif url.startswith(("postgresql:", "postgres:")):
        target = postgres_target(url)
        store = PostgresStore(
            target.conninfo,
            target.schema,
            pool_size=pool_size,
            pool_timeout_s=pool_timeout_s if target.pool_timeout_s is None else target.pool_timeout_s,
            connect_timeout_s=connect_timeout_s,
            operation_timeout_s=operation_timeout_s,
        )
    else:
        raise ValueError(f"store URL must start with sqlite:/// or postgresql://, got {url!r}")
    try:
        store.ping()  # creates the schema now, so a broken database shows up at start, not at first use
    except StoreError as exc:
        log.warning("state store not reachable yet (%s); will retry on first use", exc)
    return store
