"""Real server processes: kill -9 durability, concurrency on one shipment, two servers on one database,
uvicorn workers, raw-socket abuse. Every log is replayed through the independent checker."""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import httpx
import pytest

from tests.api.helpers import AUTH_A, Server, new_shipment
from tests.checker import GivenBox, replay

SIZES = [(20, 15, 10), (10, 10, 10), (25, 20, 15), (15, 10, 5), (30, 20, 10), (12, 9, 7)]


def box_body(n: int) -> dict[str, Any]:
    length, width, height = SIZES[n % len(SIZES)]
    return {"box_id": f"box-{n}", "size": {"length": length, "width": width, "height": height}}


def check_log(base: str, sid: str, expected_n: int | None = None) -> dict[str, Any]:
    """GET the shipment; seqs are 1..n, box_ids unique, and the log replays through the checker."""
    got = httpx.get(f"{base}/v1/shipments/{sid}", headers=AUTH_A, timeout=30)
    assert got.status_code == 200, got.text
    body: dict[str, Any] = got.json()
    log = body["placements"]
    assert [p["seq"] for p in log] == list(range(1, len(log) + 1))
    assert len({p["box_id"] for p in log}) == len(log)
    if expected_n is not None:
        assert len(log) == expected_n
    boxes = []
    for p in log:
        n = int(p["box_id"].split("-")[1])
        boxes.append(GivenBox(*SIZES[n % len(SIZES)]))
    placements = [
        (p["container"], p["position"]["x"], p["position"]["y"], p["position"]["z"],
         p["extent"]["x"], p["extent"]["y"], p["extent"]["z"])
        for p in log
    ]
    c = body["container"]
    replay((c["length"], c["width"], c["height"]), placements, support=body["support"],
           max_containers=body["max_containers"], boxes=boxes)
    assert body["boxes_placed"] == len(log)
    return body


def fire(bases: list[str], sid: str, numbers: list[int], clients: int) -> list[httpx.Response]:
    """POST the boxes from `clients` threads at once, round-robin over the servers."""
    barrier = threading.Barrier(clients)
    chunks = [numbers[i::clients] for i in range(clients)]

    def worker(i: int) -> list[httpx.Response]:
        out = []
        with httpx.Client(base_url=bases[i % len(bases)], headers=AUTH_A, timeout=60) as c:
            barrier.wait()
            for n in chunks[i]:
                out.append(c.post(f"/v1/shipments/{sid}/placements", json=box_body(n)))
        return out

    with ThreadPoolExecutor(clients) as pool:
        return [r for rs in pool.map(worker, range(clients)) for r in rs]


def check_all_acknowledged(base: str, sid: str, responses: list[httpx.Response]) -> dict[str, Any]:
    """Every request was answered 201 (the refusals are listed first: a refused box is not a lost one),
    the log holds exactly those boxes, each as it was acknowledged, and it replays through the checker."""
    refused = [(r.status_code, r.text[:300]) for r in responses if r.status_code != 201]
    assert not refused, f"{len(refused)} of {len(responses)} requests refused: {refused[:5]}"
    body = check_log(base, sid, expected_n=len(responses))
    by_box = {p["box_id"]: p for p in body["placements"]}
    for r in responses:
        assert by_box[r.json()["box_id"]] == r.json()
    return body


def test_many_simultaneous_requests_on_one_shipment(db_url: str, start_server: Callable[..., Server]) -> None:
    server = start_server(db_url)
    with httpx.Client(base_url=server.base, timeout=30) as c:
        sid = new_shipment(c, max_containers=16)["id"]
    responses = fire([server.base], sid, list(range(160)), clients=32)
    check_all_acknowledged(server.base, sid, responses)


def test_two_server_processes_on_one_database(db_url: str, start_server: Callable[..., Server]) -> None:
    a, b = start_server(db_url), start_server(db_url)
    with httpx.Client(base_url=a.base, timeout=30) as c:
        sid = new_shipment(c, max_containers=16)["id"]
    responses = fire([a.base, b.base], sid, list(range(120)), clients=16)
    body = check_all_acknowledged(a.base, sid, responses)
    # both servers answer the same log, and an idempotent repeat through the other one agrees
    assert httpx.get(f"{b.base}/v1/shipments/{sid}", headers=AUTH_A).json()["placements"] == body["placements"]
    first = body["placements"][0]
    for base in (a.base, b.base):
        n = int(first["box_id"].split("-")[1])
        again = httpx.post(f"{base}/v1/shipments/{sid}/placements", json=box_body(n), headers=AUTH_A)
        assert again.status_code == 200 and again.json() == first


def test_uvicorn_workers(db_url: str, start_server: Callable[..., Server]) -> None:
    server = start_server(db_url, PACKING_WORKERS="2")
    with httpx.Client(base_url=server.base, timeout=30) as c:
        sid = new_shipment(c)["id"]
    responses = fire([server.base], sid, list(range(60)), clients=8)
    check_all_acknowledged(server.base, sid, responses)


def test_kill_9_loses_nothing_acknowledged(db_url: str, start_server: Callable[..., Server]) -> None:
    server = start_server(db_url)
    with httpx.Client(base_url=server.base, timeout=30) as c:
        sid = new_shipment(c, max_containers=16)["id"]
    acknowledged: dict[str, dict[str, Any]] = {}
    lock = threading.Lock()
    stop = threading.Event()

    def client_loop(i: int) -> None:
        n = i
        with httpx.Client(base_url=server.base, headers=AUTH_A, timeout=10) as c:
            while not stop.is_set():
                try:
                    r = c.post(f"/v1/shipments/{sid}/placements", json=box_body(n))
                except httpx.HTTPError:
                    return  # the server died under us: this request was never acknowledged
                if r.status_code == 201:
                    with lock:
                        acknowledged[r.json()["box_id"]] = r.json()
                n += 8

    threads = [threading.Thread(target=client_loop, args=(i,)) for i in range(8)]
    for t in threads:
        t.start()
    deadline = time.monotonic() + 20
    while len(acknowledged) < 40 and time.monotonic() < deadline:
        time.sleep(0.01)
    server.kill9()  # while requests are in flight
    stop.set()
    for t in threads:
        t.join(timeout=30)
    assert len(acknowledged) >= 40
    restarted = start_server(db_url)
    body = check_log(restarted.base, sid)
    log = {p["box_id"]: p for p in body["placements"]}
    for box_id, answer in acknowledged.items():
        assert log[box_id] == answer, box_id
    # the restarted server goes on from the log's end
    r = httpx.post(f"{restarted.base}/v1/shipments/{sid}/placements", json=box_body(10_000), headers=AUTH_A)
    assert r.status_code == 201 and r.json()["seq"] == len(log) + 1


def _raw(base: str, payload: bytes) -> bytes:
    host, port = base.removeprefix("http://").split(":")
    with socket.create_connection((host, int(port)), timeout=10) as s:
        s.sendall(payload)
        s.shutdown(socket.SHUT_WR)  # EOF: a truncated body ends here instead of waiting for a timeout
        chunks = []
        try:
            while True:
                data = s.recv(65536)
                if not data:
                    break
                chunks.append(data)
        except TimeoutError:
            pass
    return b"".join(chunks)


@pytest.mark.parametrize("db_url", ["sqlite"], indirect=True)
def test_raw_socket_abuse_never_kills_the_server(db_url: str, start_server: Callable[..., Server]) -> None:
    server = start_server(db_url)
    head = (
        b"POST /v1/shipments HTTP/1.1\r\nHost: x\r\n"
        b"Authorization: Bearer key-a\r\nContent-Type: application/json\r\n"
    )
    # a chunked body streaming past the limit: 413 once it passes 64 KiB
    chunk = b"x" * 8192
    body = b"".join(b"%x\r\n%s\r\n" % (len(chunk), chunk) for _ in range(10)) + b"0\r\n\r\n"
    answer = _raw(server.base, head + b"Transfer-Encoding: chunked\r\nConnection: close\r\n\r\n" + body)
    assert answer.startswith(b"HTTP/1.1 413"), answer[:200]
    assert b"application/problem+json" in answer
    # a declared length far over the limit is refused before any byte of the body is read
    answer = _raw(server.base, head + b"Content-Length: 999999999\r\nConnection: close\r\n\r\n{")
    assert answer.startswith(b"HTTP/1.1 413"), answer[:200]
    # garbage, a truncated body, a silent client
    _raw(server.base, b"\x00\xff garbage \r\n\r\n")
    _raw(server.base, head + b"Content-Length: 100\r\nConnection: close\r\n\r\n{\"container\"")
    assert httpx.get(server.base + "/livez").status_code == 200
    assert server.proc.poll() is None


@pytest.mark.parametrize("db_url", ["sqlite"], indirect=True)
def test_open_mode_warns_at_start(db_url: str, start_server: Callable[..., Server]) -> None:
    server = start_server(db_url, PACKING_API_KEYS="")
    assert httpx.post(server.base + "/v1/shipments", json={"container": {"length": 5, "width": 5, "height": 5}}
                      ).status_code == 201
    assert "open single-tenant mode" in server.log()


def test_workers_accept_each_others_view_links(tmp_path: Path, start_server: Callable[..., Server]) -> None:
    # PACKING_VIEW_LINK_SECRET unset: `python -m service` draws one key for both workers, so a link signed by
    # either opens the page on either (each request on a new connection, spread over the workers)
    server = start_server(f"sqlite:///{tmp_path / 'links.db'}", PACKING_WORKERS="2")
    with httpx.Client(base_url=server.base, timeout=30) as c:
        sid = new_shipment(c)["id"]
    links = [httpx.post(f"{server.base}/v1/shipments/{sid}/view-links", headers=AUTH_A).json()["url"]
             for _ in range(6)]
    statuses = [httpx.get(link, timeout=30).status_code for link in links for _ in range(4)]
    assert statuses == [200] * 24
