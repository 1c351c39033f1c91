"""The Store protocol, run against a real SQLite file and a real PostgreSQL schema (conftest.py)."""

from __future__ import annotations

import uuid
from datetime import UTC, datetime, timedelta, timezone
from pathlib import Path

import numpy as np
import psycopg
import pytest

from service.engine import ContainerSpec, Placement
from service.store import (
    BoxIdConflict,
    ConflictError,
    SeqConflict,
    ShipmentClosed,
    Store,
    StoreError,
    open_store,
)
from tests.store.factories import placement_row, shipment_row


def test_shipment_roundtrip_keeps_every_field(store: Store) -> None:
    local_time = datetime(2026, 3, 1, 12, 30, 15, 123456, tzinfo=timezone(timedelta(hours=2)))
    full = shipment_row(
        tenant="tenant-x",
        reference="PO-1 ü",
        container=ContainerSpec(120, 80, 95),
        max_containers=7,
        policy="packman",
        model="packman-2026-01",
        support="full",
        created_at=local_time,
    )
    bare = shipment_row(reference=None, model=None, policy="first_fit", support="none", closed=True)
    for row in (full, bare):
        store.create_shipment(row)
        got = store.get_shipment(row.tenant, row.id)
        assert got == row
        assert got is not None and got.created_at.tzinfo == UTC
    assert full.created_at == datetime(2026, 3, 1, 10, 30, 15, 123456, tzinfo=UTC)


def test_placement_roundtrip_keeps_every_field(store: Store) -> None:
    ship = shipment_row()
    store.create_shipment(ship)
    rows = [
        placement_row(
            ship.id,
            1,
            "SKU-ü/1",
            size=(30, 20, 10),
            vertical=("height",),
            placement=Placement(0, 0, 0, 0, 20, 30, 10, "wlh", 0.1),
        ),
        placement_row(
            ship.id,
            2,
            "x" * 128,
            size=(5, 6, 7),
            vertical=("length", "height"),
            placement=Placement(2, 3, 4, 5, 7, 6, 5, "hwl", None),
        ),
        placement_row(ship.id, 3, vertical=("width",), placement=Placement(1, 79, 44, 59, 1, 1, 1, "lhw", -1e-300)),
    ]
    for row in rows:
        store.append_placement(row)
    assert store.placements(ship.id) == rows
    for row in rows:
        assert store.find_placement(ship.id, row.box_id) == row
    assert store.find_placement(ship.id, "missing") is None


def test_numpy_scalars_are_stored_as_plain_numbers(store: Store) -> None:
    ship = shipment_row()
    store.create_shipment(ship)
    n = [np.int64(v) for v in range(8)]
    p = Placement(n[1], n[2], n[3], n[4], n[5], n[6], n[7], "lwh", np.float64(0.75))  # type: ignore[arg-type]
    store.append_placement(placement_row(ship.id, 1, placement=p))
    got = store.placements(ship.id)[0].placement
    assert got == Placement(1, 2, 3, 4, 5, 6, 7, "lwh", 0.75)
    assert type(got.x) is int and type(got.score) is float


def test_placements_come_in_seq_order_after_seq(store: Store) -> None:
    ship = shipment_row()
    store.create_shipment(ship)
    for seq in range(1, 6):
        store.append_placement(placement_row(ship.id, seq, f"box-{6 - seq}"))  # box ids sort the other way
    assert [r.seq for r in store.placements(ship.id)] == [1, 2, 3, 4, 5]
    assert [r.seq for r in store.placements(ship.id, after_seq=3)] == [4, 5]
    assert store.placements(ship.id, after_seq=5) == []
    assert store.placements(uuid.uuid4().hex) == []


def test_taken_seq_raises_seq_conflict_and_changes_nothing(store: Store) -> None:
    ship = shipment_row()
    store.create_shipment(ship)
    store.append_placement(placement_row(ship.id, 1))
    store.append_placement(placement_row(ship.id, 2))
    before = store.placements(ship.id)
    for seq in (1, 2):
        with pytest.raises(SeqConflict):
            store.append_placement(placement_row(ship.id, seq, "another-box"))
    assert store.placements(ship.id) == before
    assert store.find_placement(ship.id, "another-box") is None


def test_seq_that_leaves_a_gap_is_refused(store: Store) -> None:
    ship = shipment_row()
    store.create_shipment(ship)
    with pytest.raises(ValueError, match="gap"):
        store.append_placement(placement_row(ship.id, 2))
    assert store.placements(ship.id) == []


def test_duplicate_box_id_raises_box_id_conflict(store: Store) -> None:
    ship = shipment_row()
    store.create_shipment(ship)
    first = placement_row(ship.id, 1, "SKU-1")
    store.append_placement(first)
    with pytest.raises(BoxIdConflict):
        store.append_placement(placement_row(ship.id, 2, "SKU-1"))
    # same seq and same box: the box answer wins, it is the one the API can act on (idempotency)
    with pytest.raises(BoxIdConflict):
        store.append_placement(placement_row(ship.id, 1, "SKU-1"))
    assert store.placements(ship.id) == [first]
    # box ids are per shipment
    other = shipment_row()
    store.create_shipment(other)
    store.append_placement(placement_row(other.id, 1, "SKU-1"))


def test_conflicts_share_one_base_class() -> None:
    for cls in (SeqConflict, BoxIdConflict, ShipmentClosed):
        assert issubclass(cls, ConflictError) and issubclass(cls, StoreError)


def test_closed_shipment_refuses_appends(store: Store) -> None:
    ship = shipment_row()
    store.create_shipment(ship)
    store.append_placement(placement_row(ship.id, 1))
    closed = store.close_shipment(ship.tenant, ship.id)
    assert closed is not None and closed.closed and closed.id == ship.id
    assert store.get_shipment(ship.tenant, ship.id) == closed
    with pytest.raises(ShipmentClosed):
        store.append_placement(placement_row(ship.id, 2))
    assert [r.seq for r in store.placements(ship.id)] == [1]
    assert store.close_shipment(ship.tenant, ship.id) == closed  # idempotent
    assert store.close_shipment(ship.tenant, uuid.uuid4().hex) is None


def test_absent_and_deleted_shipments_refuse_appends(store: Store) -> None:
    with pytest.raises(ShipmentClosed):
        store.append_placement(placement_row(uuid.uuid4().hex, 1))
    ship = shipment_row()
    store.create_shipment(ship)
    assert store.delete_shipment(ship.tenant, ship.id)
    with pytest.raises(ShipmentClosed):
        store.append_placement(placement_row(ship.id, 1))


def test_other_tenant_sees_nothing_and_changes_nothing(store: Store) -> None:
    ship = shipment_row(tenant="tenant-a")
    store.create_shipment(ship)
    store.append_placement(placement_row(ship.id, 1))
    assert store.get_shipment("tenant-b", ship.id) is None
    assert store.close_shipment("tenant-b", ship.id) is None
    assert store.delete_shipment("tenant-b", ship.id) is False
    assert store.get_shipment("tenant-a", ship.id) == ship  # still open, still there
    assert len(store.placements(ship.id)) == 1


def test_delete_removes_shipment_and_log(store: Store) -> None:
    ship = shipment_row()
    store.create_shipment(ship)
    for seq in (1, 2, 3):
        store.append_placement(placement_row(ship.id, seq))
    keep = shipment_row(tenant=ship.tenant)
    store.create_shipment(keep)
    store.append_placement(placement_row(keep.id, 1))

    assert store.delete_shipment(ship.tenant, ship.id) is True
    assert store.get_shipment(ship.tenant, ship.id) is None
    assert store.placements(ship.id) == []
    assert store.find_placement(ship.id, "SKU-1") is None
    assert store.delete_shipment(ship.tenant, ship.id) is False
    assert len(store.placements(keep.id)) == 1  # others untouched
    # the old log is really gone: the id can start again at seq 1 with the same box ids
    store.create_shipment(ship)
    store.append_placement(placement_row(ship.id, 1, "SKU-2"))
    assert [r.box_id for r in store.placements(ship.id)] == ["SKU-2"]


def test_duplicate_shipment_id_is_a_conflict(store: Store) -> None:
    ship = shipment_row()
    store.create_shipment(ship)
    with pytest.raises(ConflictError) as caught:
        store.create_shipment(shipment_row(id=ship.id, tenant="tenant-b", reference="other"))
    assert type(caught.value) is ConflictError
    assert store.get_shipment(ship.tenant, ship.id) == ship
    assert store.get_shipment("tenant-b", ship.id) is None


def test_everything_survives_reopening(store_url: str) -> None:
    first = open_store(store_url)
    ship = shipment_row()
    first.create_shipment(ship)
    rows = [placement_row(ship.id, seq) for seq in (1, 2, 3)]
    for row in rows:
        first.append_placement(row)
    closed = first.close_shipment(ship.tenant, ship.id)
    first.close()

    second = open_store(store_url)  # the schema exists already: creating it again is a no-op
    try:
        assert second.get_shipment(ship.tenant, ship.id) == closed
        assert second.placements(ship.id) == rows
    finally:
        second.close()


def test_closed_store_raises_store_error(store_url: str) -> None:
    opened = open_store(store_url)
    opened.ping()
    opened.close()
    opened.close()  # idempotent
    with pytest.raises(StoreError):
        opened.get_shipment("tenant-a", "x")


def test_ping_on_unreachable_sqlite_raises_store_error(tmp_path: Path) -> None:
    dead = open_store(f"sqlite:///{tmp_path / 'no-such-dir' / 'store.db'}")  # does not raise: not ready yet
    try:
        with pytest.raises(StoreError):
            dead.ping()
        with pytest.raises(StoreError):
            dead.get_shipment("tenant-a", "x")
        with pytest.raises(StoreError):
            dead.create_shipment(shipment_row())
    finally:
        dead.close()


def test_ping_on_unreachable_postgres_raises_store_error() -> None:
    # port 1 on loopback: nothing listens there, the connection is refused at once
    dead = open_store(
        "postgresql://postgres@127.0.0.1:1/test?connect_timeout=2&pool_timeout=1&schema=nowhere", pool_size=1
    )
    try:
        with pytest.raises(StoreError):
            dead.ping()
        with pytest.raises(StoreError):
            dead.append_placement(placement_row("x", 1))
    finally:
        dead.close()


def test_store_becomes_ready_once_the_database_is_there(tmp_path: Path) -> None:
    folder = tmp_path / "later"
    late = open_store(f"sqlite:///{folder / 'store.db'}")
    try:
        with pytest.raises(StoreError):
            late.ping()
        folder.mkdir()
        late.ping()  # creates the schema now
        ship = shipment_row()
        late.create_shipment(ship)
        assert late.get_shipment(ship.tenant, ship.id) == ship
    finally:
        late.close()


def test_postgres_store_survives_its_connections_being_killed(postgres_schema_url: str, postgres_url: str) -> None:
    name = f"store_kill_{uuid.uuid4().hex[:12]}"
    store = open_store(f"{postgres_schema_url}&application_name={name}", pool_size=3)
    try:
        ship = shipment_row()
        store.create_shipment(ship)
        store.append_placement(placement_row(ship.id, 1))
        with psycopg.connect(postgres_url, autocommit=True) as admin:
            # pids first, then one terminate each: inside one WHERE the planner may call
            # pg_terminate_backend on rows the name filter would have dropped
            pids = [
                pid for (pid,) in admin.execute("SELECT pid FROM pg_stat_activity WHERE application_name = %s", (name,))
            ]
            assert pids
            for pid in pids:
                admin.execute("SELECT pg_terminate_backend(%s)", (pid,))
        # every pooled connection is dead now; the pool's check replaces them before use
        assert store.get_shipment(ship.tenant, ship.id) == ship
        store.append_placement(placement_row(ship.id, 2))
        assert [r.seq for r in store.placements(ship.id)] == [1, 2]
    finally:
        store.close()
