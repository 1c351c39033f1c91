"""Store fixtures (tests/store, tests/packing): a real SQLite file per test and a real PostgreSQL schema per module.

PostgreSQL: PACKING_TEST_POSTGRES_URL, default postgresql://postgres@127.0.0.1:5432/test (trust auth).
Each test module gets a fresh random schema (`?schema=store_test_<hex>`), dropped afterwards, because
CI and other tests share the database. PostgreSQL down: the tests fail when CI is set (CI starts it),
and skip with the reason otherwise.
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Iterator
from pathlib import Path

import psycopg
import pytest

from service.store import Store, open_store

DEFAULT_POSTGRES_URL = "postgresql://postgres@127.0.0.1:5432/test"
BACKENDS = ("sqlite", "postgres")


@pytest.fixture(scope="session")
def postgres_url() -> str:
    """Base URL of the test PostgreSQL, checked to be reachable."""
    url = os.environ.get("PACKING_TEST_POSTGRES_URL", DEFAULT_POSTGRES_URL)
    try:
        with psycopg.connect(url, connect_timeout=5) as conn:
            conn.execute("SELECT 1")
    except psycopg.Error as exc:
        reason = f"PostgreSQL at {url} is not reachable: {exc}"
        if os.environ.get("CI"):
            pytest.fail(reason)
        pytest.skip(reason + " (set CI=1 to make this a failure)")
    return url


@pytest.fixture(scope="module")
def postgres_schema_url(postgres_url: str) -> Iterator[str]:
    """A store URL with a fresh schema for this module; the schema is dropped afterwards."""
    schema = f"store_test_{uuid.uuid4().hex[:12]}"
    yield f"{postgres_url}?schema={schema}"
    with psycopg.connect(postgres_url, autocommit=True) as conn:
        conn.execute(f'DROP SCHEMA IF EXISTS "{schema}" CASCADE')


@pytest.fixture(params=BACKENDS)
def store_url(request: pytest.FixtureRequest, tmp_path: Path) -> str:
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'store.db'}"  # tmp_path is absolute: sqlite:////tmp/...
    url: str = request.getfixturevalue("postgres_schema_url")
    return url


@pytest.fixture
def store(store_url: str) -> Iterator[Store]:
    opened = open_store(store_url)
    yield opened
    opened.close()
