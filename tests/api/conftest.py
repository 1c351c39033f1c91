"""Fixtures for the API tests: a database URL per backend, in-process clients, real server processes.

- `db_url` is parametrized over "sqlite" (a real file in tmp_path) and "postgres" (the real server
  at 127.0.0.1:5432, database `test`, in a fresh schema `api_<random>` dropped afterwards).
  PostgreSQL down: the postgres cases FAIL when the CI variable is set, and skip otherwise.
- `client_for(url, **settings)` builds the real app (lifespan included) behind Starlette's
  TestClient; requests go through the whole ASGI stack.
- `start_server(url, **env)` runs `python -m service` as a real process on a free port, waits for
  /readyz, and is stopped (or already killed by the test) at teardown.
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Callable, Iterator
from contextlib import ExitStack
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

from service.app import create_app
from service.settings import Settings
from tests.api.helpers import KEYS, Server, launch, wait_ready

PG_BASE = os.environ.get("PACKING_TEST_PG", "postgresql://postgres@127.0.0.1:5432/test")


def _pg_reachable() -> str | None:
    try:
        import psycopg

        with psycopg.connect(PG_BASE, connect_timeout=3) as conn:
            conn.execute("select 1")
        return None
    except Exception as exc:
        return f"PostgreSQL at {PG_BASE} is not reachable: {exc}"


def _drop_schema(schema: str) -> None:
    import psycopg

    with psycopg.connect(PG_BASE, connect_timeout=5, autocommit=True) as conn:
        conn.execute(f'DROP SCHEMA IF EXISTS "{schema}" CASCADE')


@pytest.fixture(scope="session")
def pg_problem() -> str | None:
    return _pg_reachable()


def _make_url(kind: str, tmp_path: Path, pg_problem: str | None) -> tuple[str, Callable[[], None]]:
    if kind == "sqlite":
        return f"sqlite:///{tmp_path / 'packing.db'}", lambda: None
    if pg_problem is not None:
        if os.environ.get("CI"):
            pytest.fail(pg_problem)
        pytest.skip(pg_problem)
    schema = f"api_{uuid.uuid4().hex[:12]}"
    return f"{PG_BASE}?schema={schema}", lambda: _drop_schema(schema)


@pytest.fixture(params=["sqlite", "postgres"])
def db_url(request: pytest.FixtureRequest, tmp_path: Path, pg_problem: str | None) -> Iterator[str]:
    url, cleanup = _make_url(request.param, tmp_path, pg_problem)
    yield url
    cleanup()


@pytest.fixture
def client_for(tmp_path: Path) -> Iterator[Callable[..., TestClient]]:
    with ExitStack() as stack:

        def make(url: str, **overrides: Any) -> TestClient:
            overrides.setdefault("api_keys", KEYS)
            overrides.setdefault("models_dir", tmp_path / "no-models")
            app = create_app(Settings(database_url=url, **overrides))
            client = stack.enter_context(TestClient(app, raise_server_exceptions=False))
            wait_ready(lambda: client.get("/readyz").status_code)
            return client

        yield make


@pytest.fixture
def client(db_url: str, client_for: Callable[..., TestClient]) -> TestClient:
    """A tenant-keyed app over the parametrized backend."""
    return client_for(db_url)


@pytest.fixture
def start_server(tmp_path: Path) -> Iterator[Callable[..., Server]]:
    servers: list[Server] = []

    def start(url: str, **env: str) -> Server:
        server = launch(url, tmp_path / f"server-{len(servers)}.log", **env)
        servers.append(server)
        return server

    yield start
    for server in servers:
        server.stop()


