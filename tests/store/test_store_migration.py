"""A store written by the release before units, weights and container types (none of the columns
marked `added`) opens with this release: the columns are added, its shipments read back as 1 cm
cells of one type without a payload, its placements weightless, and both old and new shipments take
placements. Both backends, from DDL generated without the added columns."""

from __future__ import annotations

import sqlite3
import uuid
from collections.abc import Iterator
from datetime import UTC, datetime
from pathlib import Path

import psycopg
import pytest

from service.engine import ContainerSpec, Grid
from service.store import open_store
from service.store.columns import ADDED_COLUMNS, TABLES, Table
from service.store.postgres import POSTGRES
from service.store.sqlite import SQLITE
from tests.store.factories import placement_row, shipment_row

OLD_ID = "0" * 31 + "1"


def before_units(table: Table) -> Table:
    """The table as the release before units created it."""
    return Table(table.name, tuple(c for c in table.columns if not c.added), table.keys, table.indexes)


OLD_SHIPMENT = (OLD_ID, "tenant-a", "PO-1", 80, 45, 60, 3, "walle", None, "corners")
OLD_PLACEMENT = (OLD_ID, 1, "old-1", 12, 7, 5, "length,width,height", 0, 0, 0, 0, 12, 7, 5, "lwh", None)


@pytest.fixture(params=("sqlite", "postgres"))
def old_store_url(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[str]:
    """A store URL whose tables are the old ones, holding one old shipment."""
    columns = ", ".join(before_units(TABLES[0]).column_names)
    placement_columns = ", ".join(before_units(TABLES[1]).column_names)
    if request.param == "sqlite":
        path = tmp_path / "old.db"
        with sqlite3.connect(path) as conn:
            conn.executescript("\n".join(SQLITE.create_table(before_units(t)) for t in TABLES))
            conn.execute(f"INSERT INTO shipments ({columns}) VALUES ({', '.join('?' * 12)})",
                         (*OLD_SHIPMENT, 0, "2026-01-01T00:00:00.000000+00:00"))
            conn.execute(f"INSERT INTO placements ({placement_columns}) VALUES ({', '.join('?' * 17)})",
                         (*OLD_PLACEMENT, "2026-01-01T00:00:01.000000+00:00"))
        yield f"sqlite:///{path}"
        return
    base: str = request.getfixturevalue("postgres_url")
    schema = f"store_old_{uuid.uuid4().hex[:12]}"
    q = f'"{schema}".'
    with psycopg.connect(base, autocommit=True) as conn:
        conn.execute(f'CREATE SCHEMA "{schema}"')
        for t in TABLES:
            conn.execute(POSTGRES.create_table(before_units(t), q).encode())
        conn.execute(f"INSERT INTO {q}shipments ({columns}) VALUES ({', '.join(['%s'] * 12)})",
                     (*OLD_SHIPMENT, False, datetime(2026, 1, 1, tzinfo=UTC)))
        conn.execute(f"INSERT INTO {q}placements ({placement_columns}) VALUES ({', '.join(['%s'] * 17)})",
                     (*OLD_PLACEMENT, datetime(2026, 1, 1, 0, 0, 1, tzinfo=UTC)))
    yield f"{base}?schema={schema}"
    with psycopg.connect(base, autocommit=True) as conn:
        conn.execute(f'DROP SCHEMA IF EXISTS "{schema}" CASCADE')


def test_an_old_store_gains_the_added_columns_and_keeps_its_shipments(old_store_url: str) -> None:
    assert ADDED_COLUMNS, "the test needs a column added since the first release"
    store = open_store(old_store_url)
    try:
        old = store.get_shipment("tenant-a", OLD_ID)
        assert old is not None
        assert old.container == ContainerSpec(80, 45, 60)
        assert old.grid == Grid() and old.container_in_unit == (80, 45, 60)
        assert old.container.max_weight is None and old.types == () and old.sequence == ()
        (first,) = store.placements(OLD_ID, 0)
        assert (first.box_id, first.weight, first.max_load, first.container_type) == ("old-1", 0.0, None, None)
        store.append_placement(placement_row(OLD_ID, 2))
        assert [p.seq for p in store.placements(OLD_ID, 0)] == [1, 2]

        new = shipment_row(grid=Grid.of("mm", 2.5), container_size=(800.5, 450, 600))
        store.create_shipment(new, None, None)
        back = store.get_shipment(new.tenant, new.id)
        assert back == new
    finally:
        store.close()
    # opening again (the columns are there now) changes nothing
    again = open_store(old_store_url)
    try:
        assert again.get_shipment("tenant-a", OLD_ID) == old
    finally:
        again.close()
