"""open_store's URL forms, and the rows' own validation (no database needed except where named)."""

from __future__ import annotations

import uuid
from datetime import UTC, datetime
from pathlib import Path

import psycopg
import pytest

from service.engine import Placement
from service.store import PostgresStore, SqliteStore, open_store
from service.store.postgres import postgres_target
from service.store.sqlite import sqlite_path
from tests.store.factories import placement_row, shipment_row


@pytest.mark.parametrize(
    "url",
    [
        "mysql://localhost/db",
        "sqlite:///",
        "sqlite:///:memory:",
        "sqlite://host/x.db",
        "sqlite:x.db",
        "sqlite:///folder/",
        "postgresql://h/db?schema=Bad-Name",
        "postgresql://h/db?schema=1abc",
        "postgresql://h/db?schema=a&schema=b",
        "postgresql://h/db?pool_timeout=soon",
        "postgresql://h/db?pool_timeout=0",
        "postgresql://h:notaport/db",
        "",
    ],
)
def test_bad_urls_raise_value_error(url: str) -> None:
    with pytest.raises(ValueError):
        open_store(url)


def test_sqlite_relative_and_absolute_paths() -> None:
    assert sqlite_path("sqlite:///data/packing.db") == "data/packing.db"
    assert sqlite_path("sqlite:////var/lib/packing.db") == "/var/lib/packing.db"


def test_relative_sqlite_path_is_relative_to_the_working_directory(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    store = open_store("sqlite:///relative.db")
    try:
        assert isinstance(store, SqliteStore)
        store.ping()
        assert (tmp_path / "relative.db").exists()
    finally:
        store.close()


def test_postgres_url_keeps_libpq_parameters_and_strips_ours() -> None:
    target = postgres_target("postgres://u@h:5433/db?sslmode=disable&schema=s_1&pool_timeout=2.5")
    assert target.schema == "s_1" and target.pool_timeout_s == 2.5
    assert target.conninfo == "postgres://u@h:5433/db?sslmode=disable"
    plain = postgres_target("postgresql://u@h/db")
    assert plain.schema is None and plain.conninfo == "postgresql://u@h/db"


def test_search_path_options_form_uses_that_schema(postgres_url: str) -> None:
    schema = f"store_opt_{uuid.uuid4().hex[:12]}"
    with psycopg.connect(postgres_url, autocommit=True) as conn:
        conn.execute(f'CREATE SCHEMA "{schema}"')
    try:
        store = open_store(f"{postgres_url}?options=-csearch_path%3D{schema}")
        try:
            assert isinstance(store, PostgresStore) and store.schema is None
            ship = shipment_row()
            store.create_shipment(ship)
            store.append_placement(placement_row(ship.id, 1))
        finally:
            store.close()
        with psycopg.connect(postgres_url) as conn:
            count = conn.execute(f'SELECT count(*) FROM "{schema}".placements WHERE shipment_id = %s', (ship.id,))
            assert count.fetchone() == (1,)
    finally:
        with psycopg.connect(postgres_url, autocommit=True) as conn:
            conn.execute(f'DROP SCHEMA IF EXISTS "{schema}" CASCADE')


def test_rows_refuse_what_the_store_could_not_keep_exactly() -> None:
    with pytest.raises(ValueError, match="timezone-aware"):
        shipment_row(created_at=datetime(2026, 1, 1))
    with pytest.raises(ValueError, match="support"):
        shipment_row(support="sideways")
    with pytest.raises(ValueError, match="max_containers"):
        shipment_row(max_containers=0)
    with pytest.raises(ValueError, match="timezone-aware"):
        placement_row("s", 1, created_at=datetime(2026, 1, 1))
    with pytest.raises(ValueError, match="vertical"):
        placement_row("s", 1, vertical=("height", "length"))  # not canonical order
    with pytest.raises(ValueError, match="vertical"):
        placement_row("s", 1, vertical=())
    with pytest.raises(ValueError, match="vertical"):
        placement_row("s", 1, vertical=("up",))
    with pytest.raises(ValueError, match="score"):
        placement_row("s", 1, placement=Placement(0, 0, 0, 0, 1, 1, 1, "lwh", float("nan")))
    with pytest.raises(ValueError, match="seq"):
        placement_row("s", 0)
    with pytest.raises(ValueError, match="size"):
        placement_row("s", 1, size=(1, 2))
    with pytest.raises(ValueError, match="box_id"):
        placement_row("s", 1, box_id="")
    assert placement_row("s", 1, created_at=datetime(2026, 1, 1, tzinfo=UTC)).size == (12, 7, 5)
