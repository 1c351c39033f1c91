"""PostgreSQL made unreachable under a real server process: every store call answers 503 problem+json
with Retry-After within 1 s, /livez stays up, and placing resumes without loss once it is back. And
PostgreSQL gone silent (a partition dropping every packet, connections left open): a call is cut
after PACKING_DB_OPERATION_TIMEOUT_S and answers 503, and placing resumes once packets flow again."""

from __future__ import annotations

import time
import uuid
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from urllib.parse import urlsplit

import httpx
import pytest

from tests.api.conftest import PG_BASE, _drop_schema
from tests.api.helpers import AUTH_A, CONTAINER, Server, assert_problem, wait_ready
from tests.api.proxy import TcpProxy

BOX = {"size": {"length": 10, "width": 10, "height": 10}}


@contextmanager
def _behind_proxy() -> Iterator[tuple[TcpProxy, str]]:
    """A TCP proxy in front of the test PostgreSQL and a store URL through it (a fresh schema, dropped after)."""
    target = urlsplit(PG_BASE)
    proxy = TcpProxy(target.port or 5432)
    schema = f"api_{uuid.uuid4().hex[:12]}"
    try:
        yield proxy, f"postgresql://{target.username}@127.0.0.1:{proxy.port}{target.path}?schema={schema}"
    finally:
        proxy.down()
        _drop_schema(schema)


def _timed(call: Callable[[], httpx.Response]) -> tuple[httpx.Response, float]:
    started = time.perf_counter()
    r = call()
    return r, time.perf_counter() - started


def test_postgres_down_answers_503_within_a_second(
    pg_problem: str | None, start_server: Callable[..., Server]
) -> None:
    if pg_problem is not None:
        pytest.skip(pg_problem)
    with _behind_proxy() as (proxy, url):
        server = start_server(url)
        with httpx.Client(base_url=server.base, headers=AUTH_A, timeout=30) as c:
            sid = c.post("/v1/shipments", json={"container": CONTAINER}).json()["id"]
            placed = c.post(f"/v1/shipments/{sid}/placements", json={"box_id": "a", **BOX})
            assert placed.status_code == 201
            proxy.down()
            calls: dict[str, Callable[[], httpx.Response]] = {
                "create": lambda: c.post("/v1/shipments", json={"container": CONTAINER}),
                "place": lambda: c.post(f"/v1/shipments/{sid}/placements", json={"box_id": "b", **BOX}),
                "read": lambda: c.get(f"/v1/shipments/{sid}"),
                "list": lambda: c.get("/v1/shipments"),
                "close": lambda: c.post(f"/v1/shipments/{sid}/close"),
            }
            for _ in range(3):  # the first calls meet dead pooled connections, later ones an empty pool
                for name, call in calls.items():
                    r, took = _timed(call)
                    assert_problem(r, 503, "store-unavailable")
                    assert r.headers["retry-after"] == "1", name
                    assert took < 1.0, (name, took)
            r, took = _timed(lambda: c.get("/readyz"))
            assert_problem(r, 503, "not-ready")
            assert took < 1.0
            assert c.get("/livez").status_code == 200
            proxy.up()
            wait_ready(lambda: c.get("/readyz").status_code, timeout=30)  # the store comes back
            again = c.post(f"/v1/shipments/{sid}/placements", json={"box_id": "a", **BOX})
            assert again.status_code == 200 and again.json() == placed.json()
            assert c.post(f"/v1/shipments/{sid}/placements", json={"box_id": "b", **BOX}).status_code == 201
            detail = c.get(f"/v1/shipments/{sid}").json()
            assert [p["box_id"] for p in detail["placements"]] == ["a", "b"]
            assert detail["closed"] is False


def test_a_silent_postgres_is_cut_off_and_placing_resumes(
    pg_problem: str | None, start_server: Callable[..., Server]
) -> None:
    if pg_problem is not None:
        pytest.skip(pg_problem)
    limit = 1.0
    with _behind_proxy() as (proxy, url):
        server = start_server(url, PACKING_DB_OPERATION_TIMEOUT_S=str(limit))
        with httpx.Client(base_url=server.base, headers=AUTH_A, timeout=30) as c:
            sid = c.post("/v1/shipments", json={"container": CONTAINER}).json()["id"]
            placed = c.post(f"/v1/shipments/{sid}/placements", json={"box_id": "a", **BOX})
            assert placed.status_code == 201
            proxy.stall()
            calls: dict[str, Callable[[], httpx.Response]] = {
                "place": lambda: c.post(f"/v1/shipments/{sid}/placements", json={"box_id": "b", **BOX}),
                "read": lambda: c.get(f"/v1/shipments/{sid}?fresh"),
                "create": lambda: c.post("/v1/shipments", json={"container": CONTAINER}),
                "readyz": lambda: c.get("/readyz"),
            }
            for name, call in calls.items():
                r, took = _timed(call)
                assert r.status_code == 503, (name, r.text)
                # the limit, plus the pool's bounded wait when the cut connections are not replaced yet
                assert took < limit + 1.5, (name, took)
            assert c.get("/livez").status_code == 200
            proxy.resume()
            wait_ready(lambda: c.get("/readyz").status_code, timeout=30)  # the store comes back
            again = c.post(f"/v1/shipments/{sid}/placements", json={"box_id": "a", **BOX})
            assert again.status_code == 200 and again.json() == placed.json()
            b = c.post(f"/v1/shipments/{sid}/placements", json={"box_id": "b", **BOX})
            assert b.status_code in (200, 201)  # 200: the cut call had committed before its answer was lost
            detail = c.get(f"/v1/shipments/{sid}").json()
            assert [p["box_id"] for p in detail["placements"]] == ["a", "b"]
        assert "no answer within 1.0 s" in server.log_path.read_text()
