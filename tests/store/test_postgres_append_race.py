"""PostgreSQL append_placement when its one statement waited for the shipment lock.

The append is one statement with one snapshot, taken before it waits for the shipment row lock, so
it cannot see a placement the lock holder commits while it waits (see service/store/postgres.py).
These tests make that happen on purpose: a raw connection takes the lock and inserts, the store's
append starts and is seen waiting on the lock in pg_stat_activity, then the holder commits. Each
outcome must be what it is without the wait: BoxIdConflict wins over SeqConflict, a seq the stale
snapshot would call a gap is classified by a fresh read, and a close or delete by the holder refuses
the append.
"""

from __future__ import annotations

import threading
import time
import uuid
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any
from urllib.parse import parse_qs, urlsplit

import psycopg
import pytest

from service.store import (
    BoxIdConflict,
    PlacementRow,
    SeqConflict,
    ShipmentClosed,
    Store,
    open_store,
)
from service.store.columns import PLACEMENT_COLUMNS, placement_values
from tests.store.factories import placement_row, shipment_row

WAIT_FOR_LOCK_S = 10.0


@dataclass
class Setup:
    store: Store
    app_name: str
    schema: str
    admin_url: str


@pytest.fixture
def setup(postgres_schema_url: str, postgres_url: str) -> Iterator[Setup]:
    name = f"store_race_{uuid.uuid4().hex[:12]}"
    schema = parse_qs(urlsplit(postgres_schema_url).query)["schema"][0]
    store = open_store(f"{postgres_schema_url}&application_name={name}", pool_size=1)
    try:
        yield Setup(store, name, schema, postgres_url)
    finally:
        store.close()


def _wait_until_blocked_on_lock(admin_url: str, app_name: str) -> None:
    with psycopg.connect(admin_url, autocommit=True) as watcher:
        deadline = time.monotonic() + WAIT_FOR_LOCK_S
        while time.monotonic() < deadline:
            row = watcher.execute(
                "SELECT count(*) FROM pg_stat_activity WHERE application_name = %s AND wait_event_type = 'Lock'",
                (app_name,),
            ).fetchone()
            if row is not None and row[0] > 0:
                return
            time.sleep(0.01)
    raise AssertionError(f"the store's append never waited for the shipment lock within {WAIT_FOR_LOCK_S} s")


def _append_while_locked(
    s: Setup, shipment_id: str, holder: Callable[[psycopg.Connection[Any]], None], row: PlacementRow
) -> BaseException | None:
    """Lock the shipment, let `holder` write inside that transaction, start the store's append, wait
    until it blocks on the lock, commit; return what the append raised (None if it returned)."""
    outcome: list[BaseException | None] = []

    def append() -> None:
        try:
            s.store.append_placement(row)
            outcome.append(None)
        except BaseException as exc:  # handed to the test thread
            outcome.append(exc)

    with psycopg.connect(s.admin_url) as admin:  # not autocommit: one open transaction
        admin.execute(f'SELECT 1 FROM "{s.schema}".shipments WHERE id = %s FOR UPDATE', (shipment_id,))
        holder(admin)
        worker = threading.Thread(target=append)
        worker.start()
        try:
            _wait_until_blocked_on_lock(s.admin_url, s.app_name)
        finally:
            admin.commit()
            worker.join(timeout=WAIT_FOR_LOCK_S)
    assert not worker.is_alive()
    return outcome[0]


def _insert(schema: str, row: PlacementRow) -> Callable[[psycopg.Connection[Any]], None]:
    sql = (
        f'INSERT INTO "{schema}".placements ({", ".join(PLACEMENT_COLUMNS)}) '
        f"VALUES ({', '.join(['%s'] * len(PLACEMENT_COLUMNS))})"
    )

    def insert(conn: psycopg.Connection[Any]) -> None:
        conn.execute(sql, placement_values(row))

    return insert


def _open_shipment_with_one_placement(store: Store) -> str:
    ship = shipment_row()
    store.create_shipment(ship)
    store.append_placement(placement_row(ship.id, 1, "first"))
    return ship.id


@pytest.mark.parametrize(
    ("seq", "box_id", "expected"),
    [
        (2, "other-box", SeqConflict),  # same seq as the holder's row
        (2, "held-box", BoxIdConflict),  # same seq and same box: the box answer wins
        (3, "held-box", BoxIdConflict),  # the stale snapshot calls seq 3 a gap; the box is taken
        (1, "held-box", BoxIdConflict),  # seq visibly taken, the box only in the holder's row
    ],
)
def test_append_that_waited_for_the_lock_sees_the_holders_row(
    setup: Setup, seq: int, box_id: str, expected: type[Exception]
) -> None:
    shipment_id = _open_shipment_with_one_placement(setup.store)
    held = placement_row(shipment_id, 2, "held-box")
    raised = _append_while_locked(
        setup, shipment_id, _insert(setup.schema, held), placement_row(shipment_id, seq, box_id)
    )
    assert type(raised) is expected, raised
    assert [(r.seq, r.box_id) for r in setup.store.placements(shipment_id)] == [(1, "first"), (2, "held-box")]


def test_append_that_waited_for_the_lock_still_refuses_a_real_gap(setup: Setup) -> None:
    shipment_id = _open_shipment_with_one_placement(setup.store)
    held = placement_row(shipment_id, 2, "held-box")
    raised = _append_while_locked(setup, shipment_id, _insert(setup.schema, held), placement_row(shipment_id, 4, "new"))
    assert isinstance(raised, ValueError) and "gap" in str(raised), raised
    assert len(setup.store.placements(shipment_id)) == 2


def test_append_that_waited_for_the_lock_goes_in_when_still_next(setup: Setup) -> None:
    shipment_id = _open_shipment_with_one_placement(setup.store)
    raised = _append_while_locked(setup, shipment_id, lambda conn: None, placement_row(shipment_id, 2, "new"))
    assert raised is None
    assert [r.box_id for r in setup.store.placements(shipment_id)] == ["first", "new"]


@pytest.mark.parametrize("change", ["close", "delete"])
def test_append_that_waited_for_the_lock_sees_a_close_or_delete(setup: Setup, change: str) -> None:
    shipment_id = _open_shipment_with_one_placement(setup.store)
    q = f'"{setup.schema}"'
    statements = {
        "close": [f"UPDATE {q}.shipments SET closed = true WHERE id = %s"],
        "delete": [f"DELETE FROM {q}.placements WHERE shipment_id = %s", f"DELETE FROM {q}.shipments WHERE id = %s"],
    }[change]

    def holder(conn: psycopg.Connection[Any]) -> None:
        for sql in statements:
            conn.execute(sql, (shipment_id,))

    raised = _append_while_locked(setup, shipment_id, holder, placement_row(shipment_id, 2, "new"))
    assert isinstance(raised, ShipmentClosed), raised
    assert len(setup.store.placements(shipment_id)) == (1 if change == "close" else 0)
