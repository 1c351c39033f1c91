"""The Store protocol: what the application layer (service.packing) calls, in worker threads. Every
method is synchronous.

Two implementations: SqliteStore (sqlite.py) and PostgresStore (postgres.py); open_store picks one
from the URL. Semantics shared by both (tests/store/test_store_backends.py runs the same tests on each):

- Tenancy: get_shipment / close_shipment / delete_shipment take the tenant and treat another tenant's
  shipment exactly like an absent one. placements / find_placement / append_placement take only the
  shipment id: the caller has already resolved the shipment through get_shipment for its tenant.
- Deleting removes the shipment row and its whole log in one transaction (a hard delete, so the id is
  simply absent afterwards). An append racing a delete either commits first and is deleted with the
  rest, or finds the shipment gone and raises ShipmentClosed.
- Closing is idempotent: closing a closed shipment returns it unchanged.
- create_shipment with an id that already exists raises ConflictError and changes nothing.
- Unreachable store: open_store still returns a store (so the service can start and report not-ready);
  the schema is created on the first call that reaches the database, and until then every call
  (ping included) raises StoreError.
- A lost commit acknowledgement (the connection dies during COMMIT) raises StoreError even though the
  row may be committed; the client's retry with the same box_id then finds it (idempotency).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from datetime import datetime
from typing import Protocol

from .rows import IdempotencyKey, PlacementRow, ShipmentPage, ShipmentRow


class Store(Protocol):
    def create_shipment(
        self, row: ShipmentRow, key: IdempotencyKey | None = None, max_open: int | None = None
    ) -> ShipmentRow:
        """Insert a new shipment and return it. ConflictError if the id exists.

        key: the tenant's idempotency key. If that key is stored (and not expired) the earlier shipment
        is returned, nothing inserted, when the fingerprints match, else IdempotencyKeyConflict; if not,
        the key is stored with the new shipment in the same transaction. Concurrent calls with one key
        create exactly one shipment. max_open: QuotaReached (nothing inserted) when the tenant already
        has that many open shipments, counted under a per-tenant lock across processes.
        """
        ...

    def list_shipments(self, page: ShipmentPage) -> list[ShipmentRow]:
        """The tenant's shipments matching the filters, newest first (created_at, then id, descending),
        starting after page.after, at most page.limit."""
        ...

    def purge(self, closed_before: datetime, keys_before: datetime) -> tuple[int, int]:
        """Delete every closed shipment created before closed_before whose log has no entry since
        then (with its log and keys), and every idempotency key stored before keys_before.
        Returns (shipments deleted, keys deleted). Open shipments are never deleted."""
        ...

    def take_tokens(self, tenant: str, n: int, rate: float, burst: float) -> float:
        """The tenant's token bucket (rate per second, at most burst, full at first): take n tokens if
        min(n, burst) are there (the balance may go below zero for n > burst) and return 0.0; else take
        nothing and return the seconds until min(n, burst) will be there. Atomic across processes."""
        ...

    def get_shipment(self, tenant: str, shipment_id: str) -> ShipmentRow | None:
        """The shipment, or None if absent, deleted, or another tenant's."""
        ...

    def placements(self, shipment_id: str, after_seq: int = 0) -> list[PlacementRow]:
        """Log entries with seq > after_seq, in ascending seq order ([] for an unknown shipment)."""
        ...

    def find_placement(self, shipment_id: str, box_id: str) -> PlacementRow | None:
        """The log entry of box_id in this shipment, or None."""
        ...

    def append_placement(self, row: PlacementRow) -> None:
        """Append row to its shipment's log in one atomic, durable transaction.

        ShipmentClosed if the shipment is closed or absent; BoxIdConflict if row.box_id is already in
        the log (checked first: it is the more specific answer); SeqConflict if row.seq is already taken;
        ValueError if row.seq would leave a gap (seq > last + 1, a caller bug). When this returns, the
        row is committed and survives kill -9 and power loss.
        """
        ...

    def append_placements(self, rows: Sequence[PlacementRow]) -> None:
        """Append several rows of ONE shipment, with consecutive seqs, in one atomic, durable transaction:
        every row or none. The same refusals as append_placement, for the first row that meets one
        (then nothing is written). Empty `rows`: nothing happens.
        """
        ...

    def append_serialised(
        self,
        shipment_id: str,
        after_seq: int,
        decide: Callable[[bool | None, list[PlacementRow]], Sequence[PlacementRow]],
    ) -> None:
        """Decide and append while holding the shipment's write lock, so no other writer (thread,
        process or replica) can append in between: lock the shipment, read its `closed` flag (None if
        it does not exist) and its log entries with seq > after_seq, call decide(closed, entries), and
        append the rows it returns as append_placements would (same refusals; nothing if it returns
        none), in one atomic, durable transaction. An exception from `decide` rolls it back. For a
        writer that keeps losing optimistic appends to others: this one cannot lose. `decide` runs
        with the lock held, so it must be quick (one decision, not a whole order's search).
        """
        ...

    def close_shipment(self, tenant: str, shipment_id: str) -> ShipmentRow | None:
        """Mark the shipment closed and return it; None if absent or another tenant's."""
        ...

    def delete_shipment(self, tenant: str, shipment_id: str) -> bool:
        """Remove the shipment and its log; False if absent or another tenant's."""
        ...

    def ping(self) -> None:
        """Round-trip to the database (creating the schema if still missing); StoreError if unreachable."""
        ...

    def close(self) -> None:
        """Release every connection. Later calls raise StoreError. Idempotent."""
        ...
