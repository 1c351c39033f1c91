"""PostgreSQL backend: psycopg 3 with a psycopg_pool.ConnectionPool of pool_size connections.

Durability: each write is one transaction committed with the server's synchronous_commit (on by
default: the WAL is flushed before COMMIT returns), so a returned append survives a crash of the
server as well as of this process.

Concurrency: append_placement locks the shipment row (SELECT ... FOR UPDATE) before it inserts,
and close/delete take the same row lock (UPDATE / SELECT ... FOR UPDATE), so for one shipment every
write is serialised across connections, processes and replicas.

append_placement is ONE statement, sent in autocommit mode, so it is its own transaction and costs
one round trip (plus the pool's checkout check) instead of BEGIN, lock, state, insert, COMMIT. It is
a CTE: `ship` locks the shipment row FOR UPDATE, `log` reads the seq of this box_id if it is already
placed and the last seq, `ins` inserts only if the shipment is open, the box new and seq == last + 1,
with ON CONFLICT DO NOTHING, and the statement returns (closed, taken, last, inserted).
Why the outcome is classified in Python, with a second query on one path: a single statement has a
single snapshot, taken before the lock wait. The locked shipment row is re-read after the wait (READ
COMMITTED re-checks locked rows), so `closed` and "deleted" are always current, but `taken` and
`last` can miss a placement the previous lock holder committed while this statement waited. A missed
row can only make the insert look allowed when it is not, and the unique indexes catch that: ON
CONFLICT DO NOTHING turns it into "not inserted" (no exception). Whenever the row was not inserted
although the snapshot saw the shipment open and the box free, append_placement re-reads (closed,
taken, last) in a fresh statement and classifies from that exactly as the old lock-then-read
transaction did: closed or gone -> ShipmentClosed, box already placed -> BoxIdConflict (it wins when
both clash, even when only the lock holder's row has the box), seq <= last -> SeqConflict,
seq > last + 1 -> ValueError (a gap, which a stale `last` could also fake). So a successful append,
an append to a closed shipment and a visibly duplicate box cost one statement; only SeqConflict and
gap refusals pay a second. If the re-read shows the row as allowed after all (only a write racing
between the two statements can do that), the answer is SeqConflict: the caller catches up and
retries. The unique constraints stay the last line of defence everywhere else and map to
SeqConflict / BoxIdConflict by constraint name. The statement's parameters carry explicit casts
because INSERT ... SELECT does not infer parameter types from the target columns (a NULL score would
otherwise be text). psycopg prepares the statement on each connection after a few executions
(prepare_threshold 5), so parsing and planning drop out of the steady state.

Connections are autocommit: a read is a single statement and costs one round trip (no BEGIN /
COMMIT around it), and so are create, append and close; delete opens an explicit transaction.
Every checkout is checked with an empty query (ConnectionPool.check_connection), so connections a
server restart left dead are replaced before use instead of failing a request. Nothing is retried
here: a write whose connection dies mid-transaction raises StoreError (a lost COMMIT
acknowledgement may hide a committed row; the client's retry with the same box_id finds it).

URL: postgresql://user@host:port/db (or postgres://), any libpq parameters in the query string, plus
two of ours, removed before the URL goes to libpq:
- `schema=NAME` puts the tables in that schema (created if missing) and qualifies every table name
  with it; NAME must match [a-z_][a-z0-9_]* (at most 63 characters). Without it the table names are
  unqualified and follow the connection's search_path, so the libpq form
  `?options=-csearch_path%3DNAME` works too (that schema must then exist already). Tests use `schema`.
- `pool_timeout=SECONDS` (default: open_store's pool_timeout_s, PACKING_DB_POOL_TIMEOUT_S, 0.5 s): how
  long a call waits for a free connection, which is also how long a call takes to fail while the server
  is down (the pool reconnects in the background; callers never wait on a connect of their own).
A call never hangs on a silent network: a server that stops answering without closing the connection
(a partition dropping packets, a frozen host) would otherwise leave a request waiting for the kernel's
TCP timeouts (minutes). A watchdog thread cuts (shuts down) the socket of any call still running
operation_timeout_s (PACKING_DB_OPERATION_TIMEOUT_S, 5 s) after it took its connection, including the
checkout check; the call then fails with StoreError (503 at the HTTP edge), and the pool replaces the
connection. A write cut that way may or may not have committed, as with any lost acknowledgement.
Schema creation runs in one transaction under a transaction-level advisory lock, so two processes
starting at once do not race on CREATE ... IF NOT EXISTS (which is not concurrency-safe by itself).
"""

from __future__ import annotations

import contextlib
import logging
import os
import re
import socket
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import datetime
from typing import Any, NoReturn, TypeVar
from urllib.parse import parse_qsl, urlencode, urlsplit, urlunsplit

import psycopg
import psycopg.conninfo
import psycopg.errors
from psycopg_pool import ConnectionPool, PoolClosed, PoolTimeout

from .columns import (
    ADDED_COLUMNS,
    CONTAINER_TYPE_COLUMNS,
    PLACEMENT_COLUMNS,
    PLACEMENTS,
    SHIPMENT_COLUMNS,
    Dialect,
    page_where,
    placement_from,
    placement_values,
    shipment_from,
    shipment_values,
    type_values,
    with_types,
    with_types_of,
)
from .errors import BoxIdConflict, ConflictError, QuotaReached, SeqConflict, ShipmentClosed, StoreError
from .rows import IdempotencyKey, PlacementRow, ShipmentPage, ShipmentRow, check_next_seq, check_run

POOL_TIMEOUT_S = 0.5
"""Default of `pool_timeout`: how long a call waits for a pooled connection before StoreError. It is
also how long a call takes to fail while the server is down, so it is kept short (an answer within 1 s)."""
PING_TIMEOUT_S = 2.0
"""ping() waits at most this (or pool_timeout if shorter): readiness probes should answer quickly."""
CONNECT_TIMEOUT_S = 2
"""libpq connect_timeout of the pool's background connects, unless the URL sets its own (psycopg treats
anything under 2 s as 2 s)."""

_SCHEMA_NAME = re.compile(r"[a-z_][a-z0-9_]{0,62}")
_SEQ_CONSTRAINT, _BOX_CONSTRAINT = (key.name for key in PLACEMENTS.keys)

T = TypeVar("T")


@dataclass(frozen=True)
class PostgresTarget:
    """A store URL taken apart: what goes to libpq, and our own parameters."""

    conninfo: str  # the URL without `schema` and `pool_timeout`
    schema: str | None
    pool_timeout_s: float | None  # None: not in the URL (the caller's default applies)


_OUR_PARAMETERS = ("schema", "pool_timeout")


def postgres_target(url: str) -> PostgresTarget:
    """Split a postgresql:// store URL. ValueError if malformed."""
    parts = urlsplit(url)
    if parts.scheme not in ("postgresql", "postgres"):
        raise ValueError(f"PostgreSQL URL must start with postgresql:// or postgres://, got {url!r}")
    try:
        parts.port  # noqa: B018 -- urlsplit checks the port only when asked
    except ValueError as exc:
        raise ValueError(f"malformed PostgreSQL URL {url!r}: {exc}") from None
    query = parse_qsl(parts.query, keep_blank_values=True)
    ours: dict[str, str] = {}
    for key, value in query:
        if key in _OUR_PARAMETERS:
            if key in ours:
                raise ValueError(f"PostgreSQL URL names `{key}` more than once: {url!r}")
            ours[key] = value
    schema = ours.get("schema")
    if schema is not None and not _SCHEMA_NAME.fullmatch(schema):
        raise ValueError(f"schema must match [a-z_][a-z0-9_]* (at most 63 characters), got {schema!r}")
    pool_timeout_s: float | None = None
    if "pool_timeout" in ours:
        try:
            pool_timeout_s = float(ours["pool_timeout"])
        except ValueError:
            raise ValueError(f"pool_timeout must be a number of seconds, got {ours['pool_timeout']!r}") from None
        if not 0 < pool_timeout_s < 3600:
            raise ValueError(f"pool_timeout must be > 0 and < 3600 seconds, got {pool_timeout_s}")
    rest = [(k, v) for k, v in query if k not in _OUR_PARAMETERS]
    conninfo = urlunsplit(parts._replace(query=urlencode(rest)))
    try:
        psycopg.conninfo.conninfo_to_dict(conninfo)
    except psycopg.ProgrammingError as exc:
        raise ValueError(f"malformed PostgreSQL URL {url!r}: {exc}") from None
    return PostgresTarget(conninfo, schema, pool_timeout_s)


POSTGRES = Dialect(
    types={"text": "text", "int": "integer", "float": "double precision", "bool": "boolean", "time": "timestamptz"},
    named_keys=True,
)
"""Keys carry their names: _unique_violation tells a seq clash from a box_id clash by constraint name."""


def _schema_ddl(q: str, schema: str | None) -> str:
    create_schema = f'CREATE SCHEMA IF NOT EXISTS "{schema}";' if schema else ""
    added = "\n".join(POSTGRES.add_column(t, c, q, if_not_exists=True) for t, c in ADDED_COLUMNS)
    return f"{create_schema}\n{POSTGRES.create_schema(q)}\n{added}\n"


_PLACEMENT_SQL_TYPES = {c.name: POSTGRES.types[c.kind] for c in PLACEMENTS.columns}
"""SQL type of each placements column (as in the DDL), for the casts in the append statement."""


def _append_sql(q: str) -> str:
    """The one-statement append (see the module docstring). Named parameters: the placement columns.
    Returns one row (closed, taken, last, inserted): closed is NULL when the shipment does not exist,
    taken the seq of this box_id if already placed, last the highest seq (0 if none), inserted 0 or 1."""
    typed = ", ".join(f"%({c})s::{_PLACEMENT_SQL_TYPES[c]}" for c in PLACEMENT_COLUMNS)
    return f"""
WITH ship AS (
    SELECT closed FROM {q}shipments WHERE id = %(shipment_id)s::text FOR UPDATE
), log AS (
    SELECT
        (SELECT seq FROM {q}placements WHERE shipment_id = %(shipment_id)s::text AND box_id = %(box_id)s::text)
            AS taken,
        (SELECT coalesce(max(seq), 0) FROM {q}placements WHERE shipment_id = %(shipment_id)s::text) AS last
), ins AS (
    INSERT INTO {q}placements ({", ".join(PLACEMENT_COLUMNS)})
    SELECT {typed}
    FROM ship, log
    WHERE NOT ship.closed AND log.taken IS NULL AND log.last + 1 = %(seq)s::integer
    ON CONFLICT DO NOTHING
    RETURNING 1
)
SELECT (SELECT closed FROM ship), log.taken, log.last, (SELECT count(*) FROM ins) FROM log
"""


def _unique_violation(exc: psycopg.errors.UniqueViolation) -> ConflictError:
    constraint = exc.diag.constraint_name
    if constraint == _BOX_CONSTRAINT:
        return BoxIdConflict(str(exc))
    if constraint == _SEQ_CONSTRAINT:
        return SeqConflict(str(exc))
    return ConflictError(str(exc))


def _refuse(row: PlacementRow, closed: bool | None, taken: int | None, last: int) -> NoReturn:
    """Raise why `row` was not appended, given its shipment's state: closed (None if the shipment
    does not exist), taken (seq of a placement with row.box_id, or None), last (highest seq, 0 if none)."""
    if closed is None:
        raise ShipmentClosed(f"shipment {row.shipment_id} does not exist")
    if closed:
        raise ShipmentClosed(f"shipment {row.shipment_id} is closed")
    if taken is not None:
        raise BoxIdConflict(f"box {row.box_id!r} is already placement {taken} of shipment {row.shipment_id}")
    check_next_seq(row, last)
    # the state allows the row after all: a concurrent write changed it between the append and the
    # re-read (or a caller guessed a seq it never read); the caller's catch-up and retry sort it out
    raise SeqConflict(f"seq {row.seq} of shipment {row.shipment_id} lost a race with a concurrent write; retry")


@contextmanager
def _translated() -> Iterator[None]:
    """psycopg and pool errors -> the store's exceptions."""
    try:
        yield
    except psycopg.errors.UniqueViolation as exc:
        raise _unique_violation(exc) from exc
    except psycopg.errors.ForeignKeyViolation as exc:
        raise ShipmentClosed(str(exc)) from exc
    except PoolTimeout as exc:
        raise StoreError(f"no PostgreSQL connection available: {exc}") from exc
    except PoolClosed as exc:
        raise StoreError("store is closed") from exc
    except psycopg.Error as exc:
        raise StoreError(f"PostgreSQL error: {exc}") from exc


log = logging.getLogger(__name__)

OPERATION_TIMEOUT_S = 5.0
"""How long a store call may hold a connection before the watchdog cuts it (see the module docstring)."""


class _Watchdog:
    """Cuts the connection of every call that outlives its deadline: shutdown(2) on the socket, which
    wakes the call's blocking wait with an error in its own thread. One daemon thread per store,
    started at the first call, checking every tenth of the limit (at most 0.1 s)."""

    def __init__(self, limit_s: float):
        self.limit_s = limit_s
        self._lock = threading.Lock()
        self._calls: dict[int, tuple[float, int]] = {}  # id(token) -> (deadline, socket fd)
        self._thread: threading.Thread | None = None
        self._closed = threading.Event()

    @contextmanager
    def watching(self, conn: psycopg.Connection[Any]) -> Iterator[None]:
        token = object()
        with self._lock:
            self._calls[id(token)] = (time.monotonic() + self.limit_s, conn.pgconn.socket)
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, name="packing-store-watchdog", daemon=True)
                self._thread.start()
        try:
            yield
        finally:
            with self._lock:
                self._calls.pop(id(token), None)  # gone already if the watchdog cut it

    def close(self) -> None:
        self._closed.set()

    def _run(self) -> None:
        while not self._closed.wait(min(0.1, self.limit_s / 10)):
            now = time.monotonic()
            # under the lock: a call still registered still owns its socket, so the fd is its own
            with self._lock:
                for key, (deadline, fd) in list(self._calls.items()):
                    if now >= deadline:
                        _cut(fd)
                        del self._calls[key]
                        log.warning("cut a PostgreSQL connection: no answer within %.1f s", self.limit_s)


def _cut(fd: int) -> None:
    with contextlib.suppress(OSError):
        sock = socket.socket(fileno=os.dup(fd))  # a duplicate: closing it leaves libpq's fd open
        try:
            sock.shutdown(socket.SHUT_RDWR)
        finally:
            sock.close()


class _WatchedPool(ConnectionPool):
    """The pool whose connection checks (at checkout and in check()) are watched: a check on a silent
    network is cut like any call, instead of holding the connection out of the pool for good."""

    def __init__(self, watchdog: _Watchdog, *args: Any, **kwargs: Any):
        self._watchdog = watchdog
        super().__init__(*args, **kwargs)

    def check_connection(self, conn: psycopg.Connection[Any]) -> None:  # type: ignore[override]
        with self._watchdog.watching(conn):
            ConnectionPool.check_connection(conn)


class _KeyRace(Exception):
    """A concurrent creation stored the same idempotency key first: roll back and read its answer."""


class PostgresStore:
    """The Store protocol on PostgreSQL. See the module docstring for the locking design."""

    def __init__(
        self,
        conninfo: str,
        schema: str | None = None,
        pool_size: int = 8,
        pool_timeout_s: float = POOL_TIMEOUT_S,
        connect_timeout_s: int = CONNECT_TIMEOUT_S,
        operation_timeout_s: float = OPERATION_TIMEOUT_S,
    ):
        if isinstance(pool_size, bool) or not isinstance(pool_size, int) or pool_size < 1:
            raise ValueError(f"pool_size must be an integer >= 1, got {pool_size!r}")
        self.schema = schema
        self._timeout = pool_timeout_s
        self._watchdog = _Watchdog(operation_timeout_s)
        q = f'"{schema}".' if schema else ""
        self._ddl = _schema_ddl(q, schema)
        self._ddl_lock_key = f"packing-store-schema:{schema or ''}"
        self._sql_shipment_select = f"SELECT {', '.join(SHIPMENT_COLUMNS)} FROM {q}shipments"
        self._sql_placement_select = f"SELECT {', '.join(PLACEMENT_COLUMNS)} FROM {q}placements"
        self._sql_log_after = f"{self._sql_placement_select} WHERE shipment_id = %s AND seq > %s ORDER BY seq"
        self._sql_shipment_insert = (
            f"INSERT INTO {q}shipments ({', '.join(SHIPMENT_COLUMNS)}) "
            f"VALUES ({', '.join(['%s'] * len(SHIPMENT_COLUMNS))})"
        )
        self._sql_append = _append_sql(q)
        self._sql_append_recheck = (
            f"SELECT (SELECT closed FROM {q}shipments WHERE id = %(shipment_id)s), "
            f"(SELECT seq FROM {q}placements WHERE shipment_id = %(shipment_id)s AND box_id = %(box_id)s), "
            f"(SELECT coalesce(max(seq), 0) FROM {q}placements WHERE shipment_id = %(shipment_id)s)"
        )
        self._sql_lock_shipment = f"SELECT closed FROM {q}shipments WHERE id = %s FOR UPDATE"
        self._sql_taken = (
            f"SELECT box_id, seq FROM {q}placements WHERE shipment_id = %s AND box_id = ANY(%s) ORDER BY seq LIMIT 1"
        )
        self._sql_last = f"SELECT coalesce(max(seq), 0) FROM {q}placements WHERE shipment_id = %s"
        self._sql_placement_insert = (
            f"INSERT INTO {q}placements ({', '.join(PLACEMENT_COLUMNS)}) "
            f"VALUES ({', '.join(['%s'] * len(PLACEMENT_COLUMNS))})"
        )
        self._sql_lock_tenant = f"SELECT 1 FROM {q}shipments WHERE id = %s AND tenant = %s FOR UPDATE"
        self._sql_close = (
            f"UPDATE {q}shipments SET closed = true WHERE id = %s AND tenant = %s "
            f"RETURNING {', '.join(SHIPMENT_COLUMNS)}"
        )
        self._sql_delete_log = f"DELETE FROM {q}placements WHERE shipment_id = %s"
        self._sql_delete_types = f"DELETE FROM {q}container_types WHERE shipment_id = %s"
        self._sql_types_select = (
            f"SELECT {', '.join(CONTAINER_TYPE_COLUMNS)} FROM {q}container_types "
            "WHERE shipment_id = %s ORDER BY position"
        )
        self._sql_types_of_page = (
            f"SELECT {', '.join(CONTAINER_TYPE_COLUMNS)} FROM {q}container_types "
            "WHERE shipment_id = ANY(%s) ORDER BY shipment_id, position"
        )
        self._sql_types_insert = (
            f"INSERT INTO {q}container_types ({', '.join(CONTAINER_TYPE_COLUMNS)}) "
            f"VALUES ({', '.join(['%s'] * len(CONTAINER_TYPE_COLUMNS))})"
        )
        self._sql_delete_shipment = f"DELETE FROM {q}shipments WHERE id = %s"
        self._sql_key_find = (
            f"SELECT k.fingerprint, {', '.join('s.' + c for c in SHIPMENT_COLUMNS)} FROM {q}idempotency_keys k "
            f"JOIN {q}shipments s ON s.id = k.shipment_id "
            "WHERE k.tenant = %s AND k.idempotency_key = %s AND k.created_at >= %s"
        )
        # an expired key is taken over; a live one (maybe committed by a concurrent call this
        # statement waited for) returns no row
        self._sql_key_store = (
            f"INSERT INTO {q}idempotency_keys AS k (tenant, idempotency_key, fingerprint, shipment_id, created_at) "
            "VALUES (%s, %s, %s, %s, %s) ON CONFLICT (tenant, idempotency_key) DO UPDATE SET "
            "fingerprint = EXCLUDED.fingerprint, shipment_id = EXCLUDED.shipment_id, created_at = EXCLUDED.created_at "
            "WHERE k.created_at < %s RETURNING 1"
        )
        self._open_lock_prefix = f"packing-open-shipments:{schema or ''}:"
        self._sql_open_count = f"SELECT count(*) FROM {q}shipments WHERE tenant = %s AND NOT closed"
        self._sql_purgeable = (
            f"SELECT id FROM {q}shipments s WHERE closed AND created_at < %(cutoff)s AND NOT EXISTS "
            f"(SELECT 1 FROM {q}placements p WHERE p.shipment_id = s.id AND p.created_at >= %(cutoff)s) "
            "LIMIT 500 FOR UPDATE SKIP LOCKED"
        )
        self._sql_purge = (
            f"DELETE FROM {q}placements WHERE shipment_id = ANY(%(ids)s)",
            f"DELETE FROM {q}idempotency_keys WHERE shipment_id = ANY(%(ids)s)",
            f"DELETE FROM {q}container_types WHERE shipment_id = ANY(%(ids)s)",
            f"DELETE FROM {q}shipments WHERE id = ANY(%(ids)s)",
        )
        self._sql_purge_keys = f"DELETE FROM {q}idempotency_keys WHERE created_at < %s"
        available = (
            "least(%(burst)s, b.tokens + %(rate)s * greatest(0, EXCLUDED.updated - b.updated))"
        )
        # ONE statement: refill by the server's clock, take n if min(n, burst) are there (else no row)
        self._sql_take = (
            f"INSERT INTO {q}rate_buckets AS b (tenant, tokens, updated) "
            "VALUES (%(tenant)s, %(burst)s - %(n)s, extract(epoch FROM clock_timestamp())) "
            f"ON CONFLICT (tenant) DO UPDATE SET tokens = {available} - %(n)s, updated = EXCLUDED.updated "
            f"WHERE {available} >= least(%(n)s, %(burst)s) RETURNING tokens"
        )
        self._sql_bucket = (
            "SELECT least(%(burst)s, tokens + %(rate)s * greatest(0, extract(epoch FROM clock_timestamp()) - updated)) "
            f"FROM {q}rate_buckets WHERE tenant = %(tenant)s"
        )

        params = psycopg.conninfo.conninfo_to_dict(conninfo)
        kwargs: dict[str, Any] = {"autocommit": True}
        if "connect_timeout" not in params:
            kwargs["connect_timeout"] = connect_timeout_s
        if "application_name" not in params:
            kwargs["application_name"] = "packing-service"
        self._pool = _WatchedPool(
            self._watchdog,
            conninfo,
            kwargs=kwargs,
            min_size=pool_size,
            max_size=pool_size,
            timeout=pool_timeout_s,
            name="packing-store",
            # one empty query per checkout (~0.03 ms on loopback) finds connections a server restart
            # or an idle timeout killed, and the pool replaces them before the call uses one
            check=self._check_connection,
            open=False,
        )
        self._pool.open(wait=False)
        self._sweeping = threading.Lock()  # held while a background check of the idle connections runs
        self._schema_lock = threading.Lock()
        self._schema_ready = False

    # -- connections -------------------------------------------------------------------------------

    def _check_connection(self, conn: psycopg.Connection[Any]) -> None:
        """The pool's checkout check (watched). When a connection is found dead, the server has likely
        dropped them all (a restart, a failover, a partition): test every idle one now, so that the pool
        replaces them at once. Else the checkout would meet them one by one and back off between them
        (the pool's first back-off is 1 s), far past the bounded pool wait. The sweep runs in a thread
        of its own: on a silent network each of its checks takes the watchdog's limit, which the
        request must not wait for (it meets the bounded pool wait instead)."""
        try:
            self._pool.check_connection(conn)
        except Exception:
            if self._sweeping.acquire(blocking=False):
                threading.Thread(target=self._sweep, name="packing-store-sweep", daemon=True).start()
            raise

    def _sweep(self) -> None:
        try:
            self._pool.check()
        except Exception as exc:  # the pool closing meanwhile: nothing left to sweep
            log.debug("idle connection sweep stopped: %s", exc)
        finally:
            self._sweeping.release()

    @contextmanager
    def _connection(self, timeout: float | None = None) -> Iterator[psycopg.Connection[Any]]:
        with (
            _translated(),
            self._pool.connection(timeout=timeout or self._timeout) as conn,
            self._watchdog.watching(conn),
        ):
            self._ensure_schema(conn)
            yield conn

    def _ensure_schema(self, conn: psycopg.Connection[Any]) -> None:
        if self._schema_ready:
            return
        with self._schema_lock:
            if self._schema_ready:
                return
            with conn.transaction():
                conn.execute("SELECT pg_advisory_xact_lock(hashtext(%s))", (self._ddl_lock_key,))
                conn.execute(self._ddl.encode())  # several statements, no parameters: simple protocol
            self._schema_ready = True

    def _read(self, run: Callable[[psycopg.Connection[Any]], T], timeout: float | None = None) -> T:
        with self._connection(timeout) as conn:
            return run(conn)

    # -- the Store protocol ------------------------------------------------------------------------

    def create_shipment(
        self, row: ShipmentRow, key: IdempotencyKey | None = None, max_open: int | None = None
    ) -> ShipmentRow:
        if key is None and max_open is None:
            with self._connection() as conn, conn.transaction():
                conn.execute(self._sql_shipment_insert, shipment_values(row))
                self._insert_types(conn, row)
            return row
        for _ in range(3):
            try:
                return self._create_checked(row, key, max_open)
            except _KeyRace:
                continue  # the key's holder committed meanwhile: the next attempt finds its shipment
        raise ConflictError(f"idempotency key of shipment {row.id} kept changing; retry")

    def _create_checked(self, row: ShipmentRow, key: IdempotencyKey | None, max_open: int | None) -> ShipmentRow:
        """One transaction: (quota lock), key lookup, (open count), insert shipment, store key."""
        with self._connection() as conn, conn.transaction():
            if max_open is not None:
                # one creation at a time per tenant (across processes) while counting its open shipments
                conn.execute("SELECT pg_advisory_xact_lock(hashtext(%s))", (self._open_lock_prefix + row.tenant,))
            if key is not None:
                found = conn.execute(self._sql_key_find, (row.tenant, key.key, key.not_before)).fetchone()
                if found is not None:
                    return key.answer(found[0], self._typed(conn, shipment_from(found[1:])))
            if max_open is not None:
                counted = conn.execute(self._sql_open_count, (row.tenant,)).fetchone()
                open_now = 0 if counted is None else int(counted[0])
                if open_now >= max_open:
                    raise QuotaReached(f"tenant {row.tenant} has {open_now} open shipments (quota {max_open})")
            conn.execute(self._sql_shipment_insert, shipment_values(row))
            self._insert_types(conn, row)
            if key is not None:
                stored = conn.execute(
                    self._sql_key_store, (row.tenant, key.key, key.fingerprint, row.id, row.created_at, key.not_before)
                ).fetchone()
                if stored is None:
                    raise _KeyRace()  # rolls this transaction (and its shipment) back
        return row

    def list_shipments(self, page: ShipmentPage) -> list[ShipmentRow]:
        where, params = page_where(page, "%s", lambda value: value)
        sql = f"{self._sql_shipment_select} WHERE {where} ORDER BY created_at DESC, id DESC LIMIT %s"
        with self._connection() as conn:
            rows = [shipment_from(r) for r in conn.execute(sql, (*params, page.limit)).fetchall()]
            typed = [r.id for r in rows if r.n_types]
            values = conn.execute(self._sql_types_of_page, (typed,)).fetchall() if typed else []
        return with_types_of(rows, values)

    def purge(self, closed_before: datetime, keys_before: datetime) -> tuple[int, int]:
        shipments = 0
        while True:  # batches of 500, each its own transaction
            with self._connection() as conn, conn.transaction():
                ids = [r[0] for r in conn.execute(self._sql_purgeable, {"cutoff": closed_before}).fetchall()]
                for sql in self._sql_purge if ids else ():
                    conn.execute(sql, {"ids": ids})
            if not ids:
                break
            shipments += len(ids)
        with self._connection() as conn:
            keys = conn.execute(self._sql_purge_keys, (keys_before,)).rowcount
        return shipments, keys

    def take_tokens(self, tenant: str, n: int, rate: float, burst: float) -> float:
        params = {"tenant": tenant, "n": float(n), "rate": float(rate), "burst": float(burst)}
        with self._connection() as conn:
            if conn.execute(self._sql_take, params).fetchone() is not None:
                return 0.0
            found = conn.execute(self._sql_bucket, params).fetchone()
        available = float(burst) if found is None else float(found[0])
        return max(0.0, min(float(n), burst) - available) / rate

    def get_shipment(self, tenant: str, shipment_id: str) -> ShipmentRow | None:
        sql = f"{self._sql_shipment_select} WHERE id = %s AND tenant = %s"
        with self._connection() as conn:
            found = conn.execute(sql, (shipment_id, tenant)).fetchone()
            return self._typed(conn, shipment_from(found)) if found else None

    def _insert_types(self, conn: psycopg.Connection[Any], row: ShipmentRow) -> None:
        if row.types:
            with conn.cursor() as cur:
                cur.executemany(self._sql_types_insert, type_values(row))

    def _typed(self, conn: psycopg.Connection[Any], row: ShipmentRow) -> ShipmentRow:
        """The row with its container types read (a shipment with several; one query more)."""
        if not row.n_types:
            return row
        return with_types(row, conn.execute(self._sql_types_select, (row.id,)).fetchall())

    def placements(self, shipment_id: str, after_seq: int = 0) -> list[PlacementRow]:
        rows = self._read(lambda conn: conn.execute(self._sql_log_after, (shipment_id, int(after_seq))).fetchall())
        return [placement_from(r) for r in rows]

    def find_placement(self, shipment_id: str, box_id: str) -> PlacementRow | None:
        sql = f"{self._sql_placement_select} WHERE shipment_id = %s AND box_id = %s"
        found = self._read(lambda conn: conn.execute(sql, (shipment_id, box_id)).fetchone())
        return placement_from(found) if found else None

    def append_placement(self, row: PlacementRow) -> None:
        params = dict(zip(PLACEMENT_COLUMNS, placement_values(row), strict=True))
        with self._connection() as conn:
            result = conn.execute(self._sql_append, params).fetchone()
            assert result is not None  # the final SELECT reads the one-row `log`
            closed, taken, last, inserted = result
            if inserted:
                return
            if closed is False and taken is None:
                # open and the box free by this statement's snapshot, which may predate a placement
                # the previous lock holder committed with this box_id (BoxIdConflict must win over
                # SeqConflict, and a stale `last` may fake a gap or a free seq): re-read, fresh
                recheck = conn.execute(self._sql_append_recheck, params).fetchone()
                assert recheck is not None  # a SELECT without FROM returns exactly one row
                closed, taken, last = recheck
        _refuse(row, closed, taken, last)

    def append_placements(self, rows: Sequence[PlacementRow]) -> None:
        """One explicit transaction: lock the shipment row, check, insert every row; all or none."""
        if not rows:
            return
        check_run(rows)
        with self._connection() as conn, conn.transaction():
            locked = conn.execute(self._sql_lock_shipment, (rows[0].shipment_id,)).fetchone()
            self._insert_run(conn, None if locked is None else bool(locked[0]), rows)

    def append_serialised(
        self,
        shipment_id: str,
        after_seq: int,
        decide: Callable[[bool | None, list[PlacementRow]], Sequence[PlacementRow]],
    ) -> None:
        # the shipment row's lock (FOR UPDATE) is what every append takes first: held to the commit
        with self._connection() as conn, conn.transaction():
            locked = conn.execute(self._sql_lock_shipment, (shipment_id,)).fetchone()
            closed = None if locked is None else bool(locked[0])
            entries = conn.execute(self._sql_log_after, (shipment_id, int(after_seq))).fetchall()
            rows = decide(closed, [placement_from(r) for r in entries])
            if rows:
                check_run(rows)
                self._insert_run(conn, closed, rows)

    def _insert_run(self, conn: psycopg.Connection[Any], closed: bool | None, rows: Sequence[PlacementRow]) -> None:
        """Inside a transaction holding the shipment row's lock (`closed` as read under it): check the
        run against the log and insert it, or raise the first refusal."""
        first = rows[0]
        sid = first.shipment_id
        found = conn.execute(self._sql_taken, (sid, [r.box_id for r in rows])).fetchone()
        last_row = conn.execute(self._sql_last, (sid,)).fetchone()
        last = 0 if last_row is None else int(last_row[0])
        if closed is None or closed:
            _refuse(first, closed, None, last)
        if found is not None:
            raise BoxIdConflict(f"box {found[0]!r} is already placement {found[1]} of shipment {sid}")
        check_next_seq(first, last)
        with conn.cursor() as cur:
            cur.executemany(self._sql_placement_insert, [placement_values(r) for r in rows])

    def close_shipment(self, tenant: str, shipment_id: str) -> ShipmentRow | None:
        with self._connection() as conn:
            found = conn.execute(self._sql_close, (shipment_id, tenant)).fetchone()
            return self._typed(conn, shipment_from(found)) if found else None

    def delete_shipment(self, tenant: str, shipment_id: str) -> bool:
        with self._connection() as conn, conn.transaction():
            if conn.execute(self._sql_lock_tenant, (shipment_id, tenant)).fetchone() is None:
                return False
            conn.execute(self._sql_delete_log, (shipment_id,))
            conn.execute(self._sql_delete_types, (shipment_id,))
            conn.execute(self._sql_delete_shipment, (shipment_id,))
        return True

    def ping(self) -> None:
        self._read(lambda conn: conn.execute("SELECT 1").fetchone(), timeout=min(PING_TIMEOUT_S, self._timeout))

    def close(self) -> None:
        self._watchdog.close()
        self._pool.close()
