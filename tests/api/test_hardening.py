"""Idempotent creation, listing, quotas and retention through the HTTP API — on SQLite and PostgreSQL,
in-process and across real server processes sharing one database."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from datetime import UTC, datetime, timedelta
from typing import Any

import httpx
from fastapi.testclient import TestClient

from service.store import open_store
from tests.api.helpers import AUTH_A, AUTH_B, CONTAINER, ROOT, Server, assert_problem, new_shipment

BOX = {"size": {"length": 10, "width": 10, "height": 10}}


def create(c: Any, key: str | bytes | None, headers: dict[str, str] = AUTH_A, **fields: Any) -> httpx.Response:
    sent: dict[str, str | bytes] = dict(headers)
    if key is not None:
        sent["Idempotency-Key"] = key
    response: httpx.Response = c.post("/v1/shipments", json={"container": CONTAINER, **fields}, headers=sent)
    return response


# -- Idempotency-Key -----------------------------------------------------------------------------------


def test_a_repeated_key_answers_the_same_shipment(client: TestClient) -> None:
    first = create(client, "order-4711", reference="PO-1")
    assert first.status_code == 201
    again = create(client, '"order-4711"', reference="PO-1", max_containers=16)  # sf-string, default spelled out
    assert again.status_code == 200 and again.json() == first.json()
    sid = first.json()["id"]
    placed = client.post(f"/v1/shipments/{sid}/placements", json={"box_id": "a", **BOX}, headers=AUTH_A)
    assert placed.status_code == 201
    later = create(client, "order-4711", reference="PO-1")
    assert later.status_code == 200 and later.json()["id"] == sid and later.json()["boxes_placed"] == 1
    other = create(client, "order-4711", reference="PO-2")
    body = assert_problem(other, 422, "idempotency-key-reused")
    assert "different payload" in body["detail"]
    assert create(client, "order-4711", AUTH_B, reference="PO-1").status_code == 201  # per tenant
    assert create(client, None).status_code == 201 and create(client, None).status_code == 201  # no key: new ones
    listed = client.get("/v1/shipments?limit=100", headers=AUTH_A).json()["shipments"]
    assert [s["id"] for s in listed].count(sid) == 1 and len(listed) == 3


def test_a_malformed_key_is_refused_and_creates_nothing(client: TestClient) -> None:
    for bad in ["x" * 256, '"' + "x" * 256 + '"', "two words", "caf\u00e9".encode("latin-1")]:
        assert_problem(create(client, bad), 422, "validation-error")
    assert client.get("/v1/shipments", headers=AUTH_A).json()["shipments"] == []


def test_keys_survive_a_restart(db_url: str, client_for: Callable[..., TestClient]) -> None:
    first = create(client_for(db_url), "k-restart")
    again = create(client_for(db_url), "k-restart")  # a second app: a fresh process's view of the store
    assert first.status_code == 201 and again.status_code == 200 and again.json()["id"] == first.json()["id"]


def test_concurrent_retries_across_two_processes_create_one_shipment(
    db_url: str, start_server: Callable[..., Server]
) -> None:
    servers = [start_server(db_url), start_server(db_url)]
    start = threading.Barrier(12)

    def attempt(n: int) -> tuple[int, str]:
        with httpx.Client(base_url=servers[n % 2].base, timeout=30) as c:
            start.wait()
            r = create(c, "same-key", reference="R")
            return r.status_code, r.json()["id"]

    with ThreadPoolExecutor(12) as pool:
        answers = list(pool.map(attempt, range(12)))
    assert sorted(status for status, _ in answers) == [200] * 11 + [201]
    assert len({sid for _, sid in answers}) == 1
    listed = httpx.get(f"{servers[0].base}/v1/shipments", headers=AUTH_A).json()["shipments"]
    assert [s["id"] for s in listed] == [answers[0][1]]


# -- GET /v1/shipments --------------------------------------------------------------------------------------


def test_listing_pages_newest_first_with_filters(client: TestClient) -> None:
    made = [new_shipment(client, reference="A" if n % 2 else "B")["id"] for n in range(7)]
    new_shipment(client, AUTH_B, reference="A")
    closed = made[1]
    assert client.post(f"/v1/shipments/{closed}/close", headers=AUTH_A).status_code == 200
    seen: list[str] = []
    url = "/v1/shipments?limit=3"
    while True:
        r = client.get(url, headers=AUTH_A)
        assert r.status_code == 200, r.text
        page = r.json()
        seen += [s["id"] for s in page["shipments"]]
        if page["next_cursor"] is None:
            break
        new_shipment(client)  # newer than the pages still to come: not in them
        url = f"/v1/shipments?limit=3&cursor={page['next_cursor']}"
    assert seen == list(reversed(made))
    only = client.get("/v1/shipments?reference=A&status=open", headers=AUTH_A).json()
    assert [s["id"] for s in only["shipments"]] == [m for m in reversed(made) if m in made[3::2]]
    assert only["next_cursor"] is None
    summary = only["shipments"][0]
    assert set(summary) == {"id", "reference", "container", "unit", "resolution", "container_cells", "max_weight",
                            "container_types", "container_sequence",
                            "max_containers", "policy", "model", "support", "closed", "created_at"}
    shut = client.get("/v1/shipments?status=closed", headers=AUTH_A).json()["shipments"]
    assert [s["id"] for s in shut] == [closed] and shut[0]["closed"] is True


def test_bad_cursor_and_limit_are_problems(client: TestClient) -> None:
    new_shipment(client)
    for cursor in ["nonsense", "bm9wZQ", "MjAyNi0wMS0wMXx4eHg"]:  # not base64 of ours, "nope", "2026-01-01|xxx"
        assert_problem(client.get(f"/v1/shipments?cursor={cursor}", headers=AUTH_A), 400, "bad-request")
    for limit in ["0", "101", "ten"]:
        assert_problem(client.get(f"/v1/shipments?limit={limit}", headers=AUTH_A), 422, "validation-error")
    assert_problem(client.get("/v1/shipments?status=lost", headers=AUTH_A), 422, "validation-error")
    assert_problem(client.get("/v1/shipments?reference=%00", headers=AUTH_A), 422, "validation-error")
    assert_problem(client.get("/v1/shipments"), 401, "unauthorized")


# -- quotas -------------------------------------------------------------------------------------------------


def test_open_shipment_and_order_quotas(db_url: str, client_for: Callable[..., TestClient]) -> None:
    c = client_for(db_url, quota_open_shipments=2, quota_boxes_per_order=3)
    first = new_shipment(c)["id"]
    keyed = create(c, "k")
    assert keyed.status_code == 201
    assert_problem(create(c, None), 409, "open-shipments-quota")
    assert create(c, "k").status_code == 200  # a repeat still answers
    assert create(c, None, AUTH_B).status_code == 201  # the other tenant has its own
    assert c.post(f"/v1/shipments/{first}/close", headers=AUTH_A).status_code == 200
    assert create(c, None).status_code == 201
    sid = keyed.json()["id"]
    boxes = [{"box_id": f"o{n}", **BOX} for n in range(4)]
    r = c.post(f"/v1/shipments/{sid}/orders", json={"boxes": boxes}, headers=AUTH_A)
    assert_problem(r, 422, "order-quota")
    assert c.get(f"/v1/shipments/{sid}", headers=AUTH_A).json()["boxes_placed"] == 0
    assert c.post(f"/v1/shipments/{sid}/orders", json={"boxes": boxes[:3]}, headers=AUTH_A).status_code == 201


def test_placement_rate_is_shared_by_two_processes(db_url: str, start_server: Callable[..., Server]) -> None:
    env = {"PACKING_QUOTA_PLACEMENTS_PER_S": "4", "PACKING_QUOTA_PLACEMENT_BURST": "4"}
    servers = [start_server(db_url, **env), start_server(db_url, **env)]
    with httpx.Client(timeout=30, headers=AUTH_A) as c:
        sid = new_shipment(c.__class__(base_url=servers[0].base, timeout=30))["id"]
        started = time.monotonic()
        answers = []
        for n in range(16):
            r = c.post(f"{servers[n % 2].base}/v1/shipments/{sid}/placements", json={"box_id": f"b{n}", **BOX})
            answers.append(r)
        elapsed = time.monotonic() - started
        placed = [r for r in answers if r.status_code == 201]
        limited = [r for r in answers if r.status_code != 201]
        assert len(placed) <= 4 + 4 * elapsed + 1, (len(placed), elapsed)
        assert len(placed) >= 4 and limited
        for r in limited:
            assert_problem(r, 429, "rate-limited")
            assert int(r.headers["retry-after"]) >= 1
        assert len(c.get(f"{servers[1].base}/v1/shipments/{sid}").json()["placements"]) == len(placed)
        other = c.post(f"{servers[1].base}/v1/shipments", json={"container": CONTAINER}, headers=AUTH_B).json()
        ok = c.post(f"{servers[1].base}/v1/shipments/{other['id']}/placements", json={"box_id": "x", **BOX},
                    headers=AUTH_B)
        assert ok.status_code == 201  # tenant b's bucket is its own
        time.sleep(1.1)
        assert c.post(f"{servers[0].base}/v1/shipments/{sid}/placements",
                      json={"box_id": "late", **BOX}).status_code == 201


# -- retention ------------------------------------------------------------------------------------------------


def _age(url: str, shipment_ids: list[str], days: int) -> None:
    """Move shipments (and their logs) `days` into the past, straight in the database."""
    store: Any = open_store(url)
    then = datetime.now(UTC) - timedelta(days=days)
    try:
        if url.startswith("sqlite"):
            with store._connection() as conn:
                for sid in shipment_ids:
                    for table, column in (("shipments", "id"), ("placements", "shipment_id")):
                        conn.execute(f"UPDATE {table} SET created_at = ? WHERE {column} = ?",
                                     (then.isoformat(timespec="microseconds"), sid))
        else:
            q = f'"{store.schema}".'
            with store._connection() as conn:
                for sid in shipment_ids:
                    conn.execute(f"UPDATE {q}shipments SET created_at = %s WHERE id = %s", (then, sid))
                    conn.execute(f"UPDATE {q}placements SET created_at = %s WHERE shipment_id = %s", (then, sid))
    finally:
        store.close()


def _purge(url: str, **env: str) -> subprocess.CompletedProcess[str]:
    full = {k: v for k, v in os.environ.items() if not k.startswith("PACKING_")}
    full.update({"PACKING_DATABASE_URL": url, **env})
    return subprocess.run([sys.executable, "-m", "service", "purge"], cwd=ROOT, env=full,
                          capture_output=True, text=True, timeout=120)


def test_the_purge_command_drops_old_closed_shipments_only(db_url: str, client_for: Callable[..., TestClient]) -> None:
    c = client_for(db_url)
    old_closed, old_open, new_closed = (new_shipment(c)["id"] for _ in range(3))
    for sid in (old_closed, old_open, new_closed):
        assert c.post(f"/v1/shipments/{sid}/placements", json={"box_id": "a", **BOX}, headers=AUTH_A).status_code == 201
    for sid in (old_closed, new_closed):
        assert c.post(f"/v1/shipments/{sid}/close", headers=AUTH_A).status_code == 200
    _age(db_url, [old_closed, old_open], days=40)
    unset = _purge(db_url)
    assert unset.returncode == 2 and "PACKING_RETENTION_DAYS" in unset.stderr
    done = _purge(db_url, PACKING_RETENTION_DAYS="30")
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("purged 1 closed shipments older than 30 days"), done.stdout
    assert_problem(c.get(f"/v1/shipments/{old_closed}", headers=AUTH_A), 404, "not-found")
    for kept in (old_open, new_closed):
        assert len(c.get(f"/v1/shipments/{kept}", headers=AUTH_A).json()["placements"]) == 1
    assert _purge(db_url, PACKING_RETENTION_DAYS="30").stdout.startswith("purged 0 ")
    down = _purge("postgresql://postgres@127.0.0.1:1/test?connect_timeout=2", PACKING_RETENTION_DAYS="30")
    assert down.returncode == 1


def test_the_background_purge(db_url: str, client_for: Callable[..., TestClient]) -> None:
    c = client_for(db_url, retention_days=30, purge_interval_s=0.2)
    sids = [new_shipment(c)["id"] for _ in range(2)]
    assert c.post(f"/v1/shipments/{sids[0]}/close", headers=AUTH_A).status_code == 200
    _age(db_url, sids, days=31)
    deadline = time.monotonic() + 20
    while c.get(f"/v1/shipments/{sids[0]}", headers=AUTH_A).status_code != 404:
        assert time.monotonic() < deadline, "the background purge did not run"
        time.sleep(0.1)
    assert c.get(f"/v1/shipments/{sids[1]}", headers=AUTH_A).status_code == 200  # open: kept


# -- the OpenAPI document says what the service does ---------------------------------------------------


def test_allow_names_every_method_of_the_path(client: TestClient) -> None:
    sid = new_shipment(client)["id"]
    for method, path, allow in [
        ("OPTIONS", f"/v1/shipments/{sid}", "GET, DELETE"),
        ("PATCH", "/v1/shipments", "GET, POST"),
        ("PUT", f"/v1/shipments/{sid}/close", "POST"),
    ]:
        r = client.request(method, path, headers=AUTH_A)
        assert_problem(r, 405, "method-not-allowed")
        assert r.headers["allow"] == allow


def test_schema_states_the_box_id_rule_and_bearer_auth(client_for: Callable[..., TestClient], db_url: str) -> None:
    import re

    from service.api.schemas import PRINTABLE

    keyed = client_for(db_url).get("/openapi.json").json()
    box_id = keyed["components"]["schemas"]["BoxIn"]["properties"]["box_id"]
    assert box_id["pattern"] == PRINTABLE and box_id["maxLength"] == 128
    assert re.fullmatch(PRINTABLE, "Ünïcødé box №1 📦") and not re.search(PRINTABLE, "tab\there")
    assert keyed["components"]["securitySchemes"]["HTTPBearer"] == {
        "type": "http", "scheme": "bearer", "description": "An API key from PACKING_API_KEYS (unneeded in open mode)",
    }
    create = keyed["paths"]["/v1/shipments"]["post"]
    assert create["security"] == [{"HTTPBearer": []}]
    assert all(p["name"].lower() != "authorization" for p in create.get("parameters", []))
    assert {p["name"] for p in create["parameters"]} == {"Idempotency-Key"}
    opened = client_for(db_url, api_keys=None).get("/openapi.json").json()
    assert opened["paths"]["/v1/shipments"]["post"]["security"] == [{"HTTPBearer": []}, {}]
