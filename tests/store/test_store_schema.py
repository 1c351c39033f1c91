"""The tables both backends create come from the one column list (service.store.columns): the same
columns in the same order, nullable where the list says, and the database itself refuses a support
name or a unit the engine does not have."""

from __future__ import annotations

import sqlite3
from collections.abc import Callable
from typing import Any
from urllib.parse import parse_qs, urlsplit

import psycopg
import pytest

from service.engine import SUPPORT_NAMES, UNITS
from service.store import Store
from service.store.columns import PLACEMENTS, SHIPMENTS, Table
from service.store.sqlite import sqlite_path

Row = tuple[Any, ...]


def catalog(store_url: str) -> tuple[Callable[[str], list[tuple[str, bool]]], Callable[[str, Row], None]]:
    """(columns(table) -> [(name, nullable)] in order, insert(sql, params) on a raw connection)."""
    if store_url.startswith("sqlite"):
        path = sqlite_path(store_url)

        def columns(table: str) -> list[tuple[str, bool]]:
            with sqlite3.connect(path) as conn:
                info = conn.execute(f"PRAGMA table_info({table})").fetchall()
            # (cid, name, type, notnull, default, pk); a primary key column is NOT NULL in a STRICT table
            return [(name, not notnull and not pk) for _, name, _, notnull, _, pk in info]

        def insert(sql: str, params: Row) -> None:
            with sqlite3.connect(path) as conn:
                conn.execute(sql, params)

        return columns, insert
    parts = urlsplit(store_url)
    schema = parse_qs(parts.query)["schema"][0]
    base = parts._replace(query="").geturl()

    def pg_columns(table: str) -> list[tuple[str, bool]]:
        with psycopg.connect(base) as conn:
            rows = conn.execute(
                "SELECT column_name, is_nullable = 'YES' FROM information_schema.columns "
                "WHERE table_schema = %s AND table_name = %s ORDER BY ordinal_position",
                (schema, table),
            ).fetchall()
        return [(str(name), bool(nullable)) for name, nullable in rows]

    def pg_insert(sql: str, params: Row) -> None:
        with psycopg.connect(base, autocommit=True) as conn:
            conn.execute(f'SET search_path TO "{schema}"')
            conn.execute(sql.replace("?", "%s"), params)

    return pg_columns, pg_insert


def expected(table: Table) -> list[tuple[str, bool]]:
    return [(c.name, c.nullable) for c in table.columns]


def test_both_tables_follow_the_column_list(store: Store, store_url: str) -> None:
    store.ping()  # creates the schema
    columns, _ = catalog(store_url)
    assert columns("shipments") == expected(SHIPMENTS)
    assert columns("placements") == expected(PLACEMENTS)


def test_the_database_refuses_a_support_the_engine_does_not_have(store: Store, store_url: str) -> None:
    store.ping()
    _, insert = catalog(store_url)
    closed_false: Any = False if store_url.startswith("postgres") else 0
    marks = ", ".join("?" * len(SHIPMENTS.columns))
    sql = f"INSERT INTO shipments ({', '.join(SHIPMENTS.column_names)}) VALUES ({marks})"

    def row(n: int, support: str, unit: str = "cm") -> Row:
        return (f"raw-{n}-{support}-{unit}", "t", None, 5, 5, 5, 1, "walle", None, support, closed_false,
                unit, 1.0, None, None, None, None, None, None, "2026-01-01T00:00:00.000000+00:00")

    for n, name in enumerate(SUPPORT_NAMES):
        insert(sql, row(n, name))
    for unit in UNITS:
        insert(sql, row(8, "corners", unit))
    with pytest.raises((sqlite3.IntegrityError, psycopg.errors.CheckViolation)):
        insert(sql, row(9, "glue"))
    with pytest.raises((sqlite3.IntegrityError, psycopg.errors.CheckViolation)):
        insert(sql, row(10, "corners", "furlong"))
