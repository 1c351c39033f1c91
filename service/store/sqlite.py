"""SQLite backend: one database file, safe for many threads and several processes.

Durability: journal_mode=WAL, synchronous=FULL (the WAL is fsynced at every commit, so a returned
append survives power loss, not only kill -9), foreign_keys=ON. The file must be on a local disk
(WAL needs shared memory; network filesystems are not supported). Needs SQLite >= 3.37 (STRICT tables).

Threads: a small pool of connections (at most pool_size), each used by one thread at a time and
opened with check_same_thread=False so that close() may close them all. Readers run in parallel
(WAL lets them read while a writer commits).
Writers: every write is one `BEGIN IMMEDIATE ... COMMIT` transaction, which takes SQLite's write lock
up front, so writers in different *processes* serialise on the file lock (waiting up to busy_timeout,
5 s) and the checks inside the transaction (closed? box_id taken? last seq?) cannot go stale. Inside
one process, writers first take a threading.Lock: SQLite's busy handler waits by sleeping in steps of
up to 100 ms, so letting threads of one process contend through it would turn short waits into long
latency spikes; the lock hands over at once.
Appends use group commit (group_commit.py): concurrent appends of one process, to any shipments,
share one transaction and so one fsync, each still checked on its own and acknowledged only after
that transaction committed. Without it a file manages about one append per fsync (~4 ms here).

WAL checkpoints: SQLite's automatic checkpoint runs inside the commit that crosses 1000 WAL pages,
holding the write lock while it copies pages back and fsyncs the database file, so every append
queued behind it waited (tens to hundreds of ms on this disk: the p99.9 of the service). Here request
connections checkpoint automatically only as a fallback (WAL_AUTOCHECKPOINT_PAGES, 40 MB), and a
background thread per store runs PRAGMA wal_checkpoint(PASSIVE) every CHECKPOINT_INTERVAL_S after
writes, on its own connection: it neither takes nor waits for the write lock, and commits go on
appending to the WAL meanwhile (SQLite restarts the WAL from its start once it is checkpointed).

URL: sqlite:///relative/path.db (relative to the working directory) or sqlite:////absolute/path.db.
The parent directory must exist. ":memory:" is refused: each pooled connection would see its own
empty database, and nothing would be durable.
"""

from __future__ import annotations

import logging
import sqlite3
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from datetime import UTC, datetime
from typing import Any

from .columns import (
    ADDED_COLUMNS,
    CONTAINER_TYPE_COLUMNS,
    PLACEMENT_COLUMNS,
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
from .errors import (
    BoxIdConflict,
    ConflictError,
    QuotaReached,
    SeqConflict,
    ShipmentClosed,
    StoreError,
)
from .group_commit import GroupCommit, Outcome
from .rows import IdempotencyKey, PlacementRow, ShipmentPage, ShipmentRow, check_next_seq, check_run

log = logging.getLogger(__name__)

BUSY_TIMEOUT_S = 5.0
"""How long a writer waits for another process's write lock (and a thread for a pooled connection)."""

WAL_AUTOCHECKPOINT_PAGES = 10_000
"""wal_autocheckpoint of the request connections: only a fallback should the background checkpointer stall."""
CHECKPOINT_INTERVAL_S = 0.5
"""The background checkpointer's period, while there were writes since its last checkpoint."""

URL_PREFIX = "sqlite:///"

SQLITE = Dialect(
    types={"text": "TEXT", "int": "INTEGER", "float": "REAL", "bool": "INTEGER", "time": "TEXT"},
    checks={"bool": "IN (0, 1)"},
    table_options={
        "shipments": "STRICT",
        "placements": "STRICT, WITHOUT ROWID",
        "idempotency_keys": "STRICT, WITHOUT ROWID",
        "rate_buckets": "STRICT",
    },
)
"""closed is 0/1, created_at ISO-8601 text (see _to_db); STRICT tables refuse values of another type."""
SCHEMA = SQLITE.create_schema()


def _add_missing_columns(conn: sqlite3.Connection) -> None:
    """Add the columns a file created by an earlier release lacks (SQLite has no ADD COLUMN IF NOT
    EXISTS): looked up and added in one write transaction, so two processes take turns."""
    conn.execute("BEGIN IMMEDIATE")
    try:
        for table, column in ADDED_COLUMNS:
            have = {r[1] for r in conn.execute(f"PRAGMA table_info({table.name})")}
            if column.name not in have:
                conn.execute(SQLITE.add_column(table, column))
        conn.execute("COMMIT")
    except BaseException:
        conn.execute("ROLLBACK")
        raise

_SHIPMENT_SELECT = f"SELECT {', '.join(SHIPMENT_COLUMNS)} FROM shipments"
_TYPES_SELECT = (
    f"SELECT {', '.join(CONTAINER_TYPE_COLUMNS)} FROM container_types WHERE shipment_id = ? ORDER BY position"
)
_TYPES_INSERT = (
    f"INSERT INTO container_types ({', '.join(CONTAINER_TYPE_COLUMNS)}) "
    f"VALUES ({', '.join('?' * len(CONTAINER_TYPE_COLUMNS))})"
)
_PLACEMENT_SELECT = f"SELECT {', '.join(PLACEMENT_COLUMNS)} FROM placements"
_LOG_AFTER = f"{_PLACEMENT_SELECT} WHERE shipment_id = ? AND seq > ? ORDER BY seq"
_SHIPMENT_INSERT = (
    f"INSERT INTO shipments ({', '.join(SHIPMENT_COLUMNS)}) VALUES ({', '.join('?' * len(SHIPMENT_COLUMNS))})"
)
_KEY_FIND = (
    f"SELECT k.fingerprint, {', '.join('s.' + c for c in SHIPMENT_COLUMNS)} FROM idempotency_keys k "
    "JOIN shipments s ON s.id = k.shipment_id WHERE k.tenant = ? AND k.idempotency_key = ? AND k.created_at >= ?"
)
_KEY_STORE = (
    "INSERT OR REPLACE INTO idempotency_keys (tenant, idempotency_key, fingerprint, shipment_id, created_at) "
    "VALUES (?, ?, ?, ?, ?)"
)
_PURGEABLE = (
    "SELECT id FROM shipments WHERE closed = 1 AND created_at < ? AND NOT EXISTS "
    "(SELECT 1 FROM placements p WHERE p.shipment_id = shipments.id AND p.created_at >= ?) LIMIT 500"
)
_PLACEMENT_INSERT = (
    f"INSERT INTO placements ({', '.join(PLACEMENT_COLUMNS)}) VALUES ({', '.join('?' * len(PLACEMENT_COLUMNS))})"
)


def sqlite_path(url: str) -> str:
    """The file path in a sqlite:/// URL. ValueError for anything else."""
    if not url.startswith(URL_PREFIX):
        raise ValueError(f"SQLite URL must look like sqlite:///relative.db or sqlite:////abs/path.db, got {url!r}")
    path = url[len(URL_PREFIX) :]
    if not path or path.endswith("/"):
        raise ValueError(f"SQLite URL has no file name: {url!r}")
    if path == ":memory:" or path.startswith("file:"):
        raise ValueError(f"SQLite URL must name a file on disk (in-memory databases are not durable): {url!r}")
    return path


# created_at is the last column of both tables (see columns.py): stored as ISO-8601 text in UTC,
# always with microseconds, so that text order is time order.
def _to_db(values: tuple[Any, ...]) -> tuple[Any, ...]:
    return (*values[:-1], _iso(values[-1]))


def _from_db(values: Sequence[Any]) -> tuple[Any, ...]:
    return (*values[:-1], datetime.fromisoformat(values[-1]))


def _stored(value: Any) -> Any:
    """A listing's parameter as stored: a datetime as ISO text, a bool as 0/1."""
    if isinstance(value, datetime):
        return _iso(value)
    return int(value) if isinstance(value, bool) else value


def _iso(moment: datetime) -> str:
    """A datetime as stored (see _to_db): UTC ISO-8601 with microseconds, so text order is time order."""
    return moment.astimezone(UTC).isoformat(timespec="microseconds")


def _integrity_error(exc: sqlite3.IntegrityError) -> ConflictError:
    message = str(exc)
    if "placements.box_id" in message:
        return BoxIdConflict(message)
    if "placements.seq" in message:
        return SeqConflict(message)
    if "FOREIGN KEY" in message:
        return ShipmentClosed(message)
    return ConflictError(message)


@contextmanager
def _translated() -> Iterator[None]:
    """sqlite3 errors -> the store's exceptions."""
    try:
        yield
    except sqlite3.IntegrityError as exc:
        raise _integrity_error(exc) from exc
    except sqlite3.Error as exc:
        raise StoreError(f"SQLite error: {exc}") from exc


class SqliteStore:
    """The Store protocol on one SQLite file. See the module docstring for the concurrency design."""

    def __init__(self, path: str, pool_size: int = 8):
        if isinstance(pool_size, bool) or not isinstance(pool_size, int) or pool_size < 1:
            raise ValueError(f"pool_size must be an integer >= 1, got {pool_size!r}")
        self.path = path
        self._slots = threading.BoundedSemaphore(pool_size)
        self._idle: list[sqlite3.Connection] = []
        self._idle_lock = threading.Lock()
        self._write_lock = threading.Lock()
        self._schema_lock = threading.Lock()
        self._schema_ready = False
        self._closed = False
        self._appends: GroupCommit[tuple[PlacementRow, tuple[Any, ...]]] = GroupCommit(self._commit_appends)
        self._written = threading.Event()
        """Set by every write transaction; the checkpointer clears it."""
        self._stop = threading.Event()
        self._checkpointer = threading.Thread(target=self._checkpoint_loop, name="sqlite-checkpoint", daemon=True)
        self._checkpointer.start()

    # -- connections -------------------------------------------------------------------------------

    def _connect(self) -> sqlite3.Connection:
        # isolation_level=None: no implicit BEGIN; every transaction below is explicit
        conn = sqlite3.connect(self.path, timeout=BUSY_TIMEOUT_S, isolation_level=None, check_same_thread=False)
        try:
            conn.execute(f"PRAGMA busy_timeout = {int(BUSY_TIMEOUT_S * 1000)}")
            mode = conn.execute("PRAGMA journal_mode = WAL").fetchone()[0]
            if str(mode).lower() != "wal":
                raise StoreError(f"SQLite file {self.path!r} refused WAL mode (journal_mode={mode})")
            conn.execute("PRAGMA synchronous = FULL")
            conn.execute("PRAGMA foreign_keys = ON")
            conn.execute(f"PRAGMA wal_autocheckpoint = {WAL_AUTOCHECKPOINT_PAGES}")
        except BaseException:
            conn.close()
            raise
        return conn

    @contextmanager
    def _connection(self) -> Iterator[sqlite3.Connection]:
        """A pooled connection with the schema in place; sqlite3 errors inside become store errors."""
        if self._closed:
            raise StoreError("store is closed")
        if not self._slots.acquire(timeout=BUSY_TIMEOUT_S):
            raise StoreError(f"no SQLite connection free within {BUSY_TIMEOUT_S} s")
        conn: sqlite3.Connection | None = None
        try:
            with _translated():
                with self._idle_lock:
                    conn = self._idle.pop() if self._idle else None
                if conn is None:
                    conn = self._connect()
                self._ensure_schema(conn)
                yield conn
        finally:
            if conn is not None:
                self._give_back(conn)
            self._slots.release()

    def _give_back(self, conn: sqlite3.Connection) -> None:
        if conn.in_transaction:  # an exception escaped mid-transaction
            try:
                conn.rollback()
            except sqlite3.Error:
                conn.close()
                return
        with self._idle_lock:
            if self._closed:
                conn.close()
            else:
                self._idle.append(conn)

    def _ensure_schema(self, conn: sqlite3.Connection) -> None:
        if self._schema_ready:
            return
        with self._schema_lock:
            if not self._schema_ready:
                # BEGIN IMMEDIATE: two processes creating the schema at once take turns
                conn.executescript(f"BEGIN IMMEDIATE;\n{SCHEMA}\nCOMMIT;")
                _add_missing_columns(conn)
                self._schema_ready = True

    @contextmanager
    def _write(self, durable: bool = True) -> Iterator[sqlite3.Connection]:
        """One BEGIN IMMEDIATE transaction, committed on success, rolled back on any exception.

        durable=False: the commit is not synced (synchronous=OFF for this transaction only; the next
        durable commit syncs it with its own), for state whose loss at a power cut does no harm."""
        with self._connection() as conn:
            if not self._write_lock.acquire(timeout=BUSY_TIMEOUT_S):
                raise StoreError(f"SQLite writer lock not free within {BUSY_TIMEOUT_S} s")
            try:
                if not durable:
                    conn.execute("PRAGMA synchronous = OFF")
                conn.execute("BEGIN IMMEDIATE")
                try:
                    yield conn
                    conn.execute("COMMIT")
                    self._written.set()
                except BaseException:
                    if conn.in_transaction:
                        conn.rollback()
                    raise
            finally:
                if not durable:
                    conn.execute("PRAGMA synchronous = FULL")
                self._write_lock.release()

    def _query(self, sql: str, params: Sequence[Any]) -> list[Any]:
        with self._connection() as conn:
            return conn.execute(sql, params).fetchall()

    # -- the Store protocol ------------------------------------------------------------------------

    def create_shipment(
        self, row: ShipmentRow, key: IdempotencyKey | None = None, max_open: int | None = None
    ) -> ShipmentRow:
        values = _to_db(shipment_values(row))
        # BEGIN IMMEDIATE: the key lookup, the open count and the inserts see no concurrent writer
        with self._write() as conn:
            if key is not None:
                found = conn.execute(_KEY_FIND, (row.tenant, key.key, _iso(key.not_before))).fetchone()
                if found is not None:
                    return key.answer(found[0], self._typed(shipment_from(_from_db(found[1:])), conn))
            if max_open is not None:
                count = conn.execute("SELECT count(*) FROM shipments WHERE tenant = ? AND closed = 0", (row.tenant,))
                if (open_now := count.fetchone()[0]) >= max_open:
                    raise QuotaReached(f"tenant {row.tenant} has {open_now} open shipments (quota {max_open})")
            conn.execute(_SHIPMENT_INSERT, values)
            conn.executemany(_TYPES_INSERT, type_values(row))
            if key is not None:
                conn.execute(_KEY_STORE, (row.tenant, key.key, key.fingerprint, row.id, values[-1]))
        return row

    def list_shipments(self, page: ShipmentPage) -> list[ShipmentRow]:
        where, params = page_where(page, "?", _stored)
        sql = f"{_SHIPMENT_SELECT} WHERE {where} ORDER BY created_at DESC, id DESC LIMIT ?"
        with self._connection() as conn:
            rows = [shipment_from(_from_db(r)) for r in conn.execute(sql, (*params, page.limit)).fetchall()]
            typed = [r.id for r in rows if r.n_types]
            values = conn.execute(
                f"SELECT {', '.join(CONTAINER_TYPE_COLUMNS)} FROM container_types "
                f"WHERE shipment_id IN ({', '.join('?' * len(typed))}) ORDER BY shipment_id, position",
                typed,
            ).fetchall() if typed else []
        return with_types_of(rows, values)

    def purge(self, closed_before: datetime, keys_before: datetime) -> tuple[int, int]:
        cutoff = _iso(closed_before)
        shipments = 0
        while True:  # batches of 500: the write lock is held briefly each time
            with self._write() as conn:
                ids = [r[0] for r in conn.execute(_PURGEABLE, (cutoff, cutoff)).fetchall()]
                if not ids:
                    break
                marks = ", ".join("?" * len(ids))
                conn.execute(f"DELETE FROM placements WHERE shipment_id IN ({marks})", ids)
                conn.execute(f"DELETE FROM idempotency_keys WHERE shipment_id IN ({marks})", ids)
                conn.execute(f"DELETE FROM container_types WHERE shipment_id IN ({marks})", ids)
                conn.execute(f"DELETE FROM shipments WHERE id IN ({marks})", ids)
            shipments += len(ids)
        with self._write() as conn:
            keys = conn.execute("DELETE FROM idempotency_keys WHERE created_at < ?", (_iso(keys_before),)).rowcount
        return shipments, keys

    def take_tokens(self, tenant: str, n: int, rate: float, burst: float) -> float:
        # not durable: a bucket lost at a power cut refills, and syncing it would double the fsyncs
        with self._write(durable=False) as conn:
            now = time.time()
            found = conn.execute("SELECT tokens, updated FROM rate_buckets WHERE tenant = ?", (tenant,)).fetchone()
            tokens, updated = found if found is not None else (burst, now)
            available = min(burst, tokens + rate * max(0.0, now - updated))
            need = min(float(n), burst)
            if available < need:
                return (need - available) / rate
            conn.execute(
                "INSERT OR REPLACE INTO rate_buckets (tenant, tokens, updated) VALUES (?, ?, ?)",
                (tenant, available - n, now),
            )
        return 0.0

    def get_shipment(self, tenant: str, shipment_id: str) -> ShipmentRow | None:
        rows = self._query(f"{_SHIPMENT_SELECT} WHERE id = ? AND tenant = ?", (shipment_id, tenant))
        return self._typed(shipment_from(_from_db(rows[0]))) if rows else None

    def _typed(self, row: ShipmentRow, conn: sqlite3.Connection | None = None) -> ShipmentRow:
        """The row with its container types read (a shipment with several; one query more)."""
        if not row.n_types:
            return row
        if conn is not None:
            return with_types(row, conn.execute(_TYPES_SELECT, (row.id,)).fetchall())
        return with_types(row, self._query(_TYPES_SELECT, (row.id,)))

    def placements(self, shipment_id: str, after_seq: int = 0) -> list[PlacementRow]:
        return [placement_from(_from_db(r)) for r in self._query(_LOG_AFTER, (shipment_id, int(after_seq)))]

    def find_placement(self, shipment_id: str, box_id: str) -> PlacementRow | None:
        rows = self._query(f"{_PLACEMENT_SELECT} WHERE shipment_id = ? AND box_id = ?", (shipment_id, box_id))
        return placement_from(_from_db(rows[0])) if rows else None

    def append_placement(self, row: PlacementRow) -> None:
        # concurrent appends (to any shipments) share one transaction and one fsync: group_commit.py
        self._appends.submit((row, _to_db(placement_values(row))))

    def _commit_appends(self, batch: Sequence[tuple[PlacementRow, tuple[Any, ...]]]) -> list[Outcome]:
        """One BEGIN IMMEDIATE transaction for the whole batch; each append is checked on its own."""
        outcomes: list[Outcome] = []
        try:
            with self._write() as conn:
                for row, values in batch:
                    try:
                        _append_one(conn, row, values)
                        outcomes.append(None)
                    except (ConflictError, ValueError) as exc:  # checked before inserting: nothing written
                        outcomes.append(exc)
                    except sqlite3.IntegrityError as exc:  # the statement alone was rolled back
                        outcomes.append(_integrity_error(exc))
        except StoreError as exc:  # BEGIN, an insert or COMMIT failed: the whole batch rolled back
            return [exc, *(_batch_failed(exc) for _ in batch[1:])]
        return outcomes

    def append_placements(self, rows: Sequence[PlacementRow]) -> None:
        if not rows:
            return
        # one BEGIN IMMEDIATE transaction: the first refusal raises and _write rolls everything back
        with self._write() as conn:
            _append_run(conn, rows)

    def append_serialised(
        self,
        shipment_id: str,
        after_seq: int,
        decide: Callable[[bool | None, list[PlacementRow]], Sequence[PlacementRow]],
    ) -> None:
        # BEGIN IMMEDIATE holds the database's write lock (every process) from the read to the commit
        with self._write() as conn:
            found = conn.execute("SELECT closed FROM shipments WHERE id = ?", (shipment_id,)).fetchone()
            entries = conn.execute(_LOG_AFTER, (shipment_id, int(after_seq))).fetchall()
            rows = decide(None if found is None else bool(found[0]), [placement_from(_from_db(r)) for r in entries])
            if rows:
                _append_run(conn, rows)

    def close_shipment(self, tenant: str, shipment_id: str) -> ShipmentRow | None:
        with self._write() as conn:
            conn.execute("UPDATE shipments SET closed = 1 WHERE id = ? AND tenant = ?", (shipment_id, tenant))
            found = conn.execute(f"{_SHIPMENT_SELECT} WHERE id = ? AND tenant = ?", (shipment_id, tenant)).fetchone()
        return self._typed(shipment_from(_from_db(found))) if found else None

    def delete_shipment(self, tenant: str, shipment_id: str) -> bool:
        with self._write() as conn:
            found = conn.execute("SELECT 1 FROM shipments WHERE id = ? AND tenant = ?", (shipment_id, tenant))
            if found.fetchone() is None:
                return False
            # explicit, rather than relying on ON DELETE CASCADE alone: the log must go even if a
            # connection were ever opened without foreign_keys=ON
            conn.execute("DELETE FROM placements WHERE shipment_id = ?", (shipment_id,))
            conn.execute("DELETE FROM container_types WHERE shipment_id = ?", (shipment_id,))
            conn.execute("DELETE FROM shipments WHERE id = ?", (shipment_id,))
        return True

    def ping(self) -> None:
        self._query("SELECT 1", ())

    def close(self) -> None:
        with self._idle_lock:
            self._closed = True
            idle, self._idle = self._idle, []
        for conn in idle:
            conn.close()
        self._stop.set()
        self._written.set()  # wakes the checkpointer, which sees _stop
        if self._checkpointer is not threading.current_thread():
            self._checkpointer.join(timeout=BUSY_TIMEOUT_S)

    def _checkpoint_loop(self) -> None:
        """Checkpoint the WAL in the background (see the module docstring); ends with close()."""
        conn: sqlite3.Connection | None = None
        try:
            while not self._stop.is_set():
                self._written.wait()
                if self._stop.wait(CHECKPOINT_INTERVAL_S):
                    break
                self._written.clear()
                try:
                    if conn is None:
                        conn = sqlite3.connect(
                            self.path, timeout=BUSY_TIMEOUT_S, isolation_level=None, check_same_thread=False
                        )
                    conn.execute("PRAGMA wal_checkpoint(PASSIVE)").fetchone()
                except sqlite3.Error as exc:  # busy, or the file is gone: the next round tries again
                    log.debug("background WAL checkpoint of %s failed: %s", self.path, exc)
        finally:
            if conn is not None:
                conn.close()


def _append_one(conn: sqlite3.Connection, row: PlacementRow, values: tuple[Any, ...]) -> None:
    """Inside an open write transaction: check row against its shipment and log, then insert it."""
    sid = row.shipment_id
    # one statement for the three checks: under load each statement waits for the GIL again among the
    # other threads, so a group commit's wall time grows with its statement count
    closed, taken, last = conn.execute(_APPEND_CHECK, (sid, row.box_id)).fetchone()
    if closed is None:
        raise ShipmentClosed(f"shipment {sid} does not exist")
    if closed:
        raise ShipmentClosed(f"shipment {sid} is closed")
    if taken is not None:
        raise BoxIdConflict(f"box {row.box_id!r} is already placement {taken} of shipment {sid}")
    check_next_seq(row, last)
    conn.execute(_PLACEMENT_INSERT, values)


_APPEND_CHECK = """SELECT (SELECT closed FROM shipments WHERE id = ?1),
    (SELECT seq FROM placements WHERE shipment_id = ?1 AND box_id = ?2),
    (SELECT coalesce(max(seq), 0) FROM placements WHERE shipment_id = ?1)"""
"""(the shipment's closed flag or NULL when it does not exist, the seq holding this box_id or NULL, the
last seq) of an append, inside its write transaction."""


def _append_run(conn: sqlite3.Connection, rows: Sequence[PlacementRow]) -> None:
    """Inside an open write transaction: check and insert consecutive rows of one shipment (all or none:
    the first refusal raises, and the caller's transaction rolls back)."""
    check_run(rows)
    values = [_to_db(placement_values(row)) for row in rows]
    _taken(conn, rows)
    _append_one(conn, rows[0], values[0])
    conn.executemany(_PLACEMENT_INSERT, values[1:])


def _taken(conn: sqlite3.Connection, rows: Sequence[PlacementRow]) -> None:
    """BoxIdConflict if any of the rows' box_ids is already in the log (inside the write transaction)."""
    sid = rows[0].shipment_id
    ids = [r.box_id for r in rows]
    for start in range(0, len(ids), 500):  # SQLite's bound-parameter limit
        chunk = ids[start : start + 500]
        found = conn.execute(
            f"SELECT box_id, seq FROM placements WHERE shipment_id = ? AND box_id IN ({', '.join('?' * len(chunk))})",
            (sid, *chunk),
        ).fetchone()
        if found is not None:
            raise BoxIdConflict(f"box {found[0]!r} is already placement {found[1]} of shipment {sid}")


def _batch_failed(exc: StoreError) -> StoreError:
    error = StoreError(str(exc))
    error.__cause__ = exc.__cause__
    return error
