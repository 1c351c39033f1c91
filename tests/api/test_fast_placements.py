"""The placement fast path (service.api.placements.PlacementFastPath) answers exactly as the FastAPI route.

The same script of requests runs against an app with the fast path and one without it (each on its own
fresh database of the parametrized backend); every answer must match: status, content type, the
Retry-After / WWW-Authenticate headers and the JSON body (shipment ids, which differ, replaced by "<id>").
The script covers what a placement can answer: 201, a retry's 200, every refusal (400, 401, 404, 409,
413, 415, 422 of each kind) and look-ahead with upcoming boxes.
"""

from __future__ import annotations

import json
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

from service.api.placements import PlacementFastPath
from tests.api.helpers import AUTH_A, AUTH_B, CONTAINER

Answer = tuple[int, str, dict[str, str], Any]


def _answer(r: Any, ids: list[str]) -> Answer:
    text = r.text
    for n, sid in enumerate(ids):
        text = text.replace(sid, f"<id{n}>")
    headers = {k: r.headers[k] for k in ("retry-after", "www-authenticate") if k in r.headers}
    return r.status_code, r.headers.get("content-type", ""), headers, json.loads(text) if text else None


def _script(client: TestClient) -> list[Answer]:
    out: list[Answer] = []
    ids: list[str] = []

    def post(path: str, body: Any = None, raw: bytes | None = None, headers: dict[str, str] | None = None) -> None:
        hdrs = {**AUTH_A, "Content-Type": "application/json", **(headers or {})}
        content = raw if raw is not None else json.dumps(body).encode()
        out.append(_answer(client.post(path, content=content, headers=hdrs), ids))

    created = client.post("/v1/shipments", json={"container": CONTAINER, "max_containers": 1}, headers=AUTH_A)
    assert created.status_code == 201
    ids.append(created.json()["id"])
    small = client.post("/v1/shipments", json={"container": {"length": 10, "width": 10, "height": 10},
                                               "max_containers": 1}, headers=AUTH_A)
    ids.append(small.json()["id"])
    at = f"/v1/shipments/{ids[0]}/placements"
    box = {"length": 30, "width": 20, "height": 10}
    post(at, {"box_id": "a", "size": box})  # 201
    post(at, {"box_id": "b", "size": {"length": 12, "width": 9, "height": 7}, "vertical": ["height"],
              "upcoming": [{"size": box}, {"size": {"length": 40, "width": 40, "height": 40}}]})  # look-ahead
    post(at, {"box_id": "a", "size": box})  # a retry: 200, the stored answer
    post(at, {"box_id": "a", "size": {"length": 5, "width": 5, "height": 5}})  # 409 box_id reused
    post(at, {"box_id": "c", "size": {"length": 81, "width": 5, "height": 5}})  # 422 fits no orientation
    post(at, {"box_id": "c", "size": {"length": 10.5, "width": 5, "height": 5}, "weight": 2.5})  # 201, rounded up
    post(at, {"box_id": "d", "size": {"length": -1, "width": 5, "height": 5}})  # 422 validation
    post(at, {"box_id": "d", "size": {"length": 839.0, "width": 5, "height": 5}})  # integral float, too long
    post(at, {"box_id": "", "size": box})  # 422 empty box_id
    post(at, {"box_id": "d\n", "size": box})  # 422 not printable
    post(at, {"box_id": "d", "size": box, "unknown": 1})  # 422 extra field
    post(at, [1, 2])  # 422 not an object
    post(at, raw=b'{"box_id": "d", "size": ')  # 400 malformed JSON
    post(at, raw=b"")  # 400 empty body
    post(at, raw=b"\xff\xfe")  # 400 not UTF-8
    post(at, {"box_id": "d", "size": box}, headers={"Content-Type": "text/plain"})  # 415
    post(at, {"box_id": "d", "size": box}, headers={"Authorization": "Bearer nope"})  # 401
    post(at, {"box_id": "d", "size": box}, headers=AUTH_B)  # 404: another tenant's shipment
    post(at, {"box_id": "d" * 200, "size": box})  # 422 box_id too long
    post(at, raw=b'{"box_id": "d", "size": ' + b" " * 70_000 + b"}")  # 413 over max_body_bytes
    post("/v1/shipments/" + "0" * 32 + "/placements", {"box_id": "d", "size": box})  # 404 unknown
    post("/v1/shipments/not-an-id/placements", {"box_id": "d", "size": box})  # 404 malformed id
    tiny = f"/v1/shipments/{ids[1]}/placements"
    post(tiny, {"box_id": "t1", "size": {"length": 10, "width": 10, "height": 6}})
    post(tiny, {"box_id": "t2", "size": {"length": 10, "width": 10, "height": 6}})  # 422 no-feasible-position
    client.post(f"/v1/shipments/{ids[1]}/close", headers=AUTH_A)
    post(tiny, {"box_id": "t3", "size": {"length": 1, "width": 1, "height": 1}})  # 409 closed
    post(tiny, {"box_id": "t1", "size": {"length": 10, "width": 10, "height": 6}})  # closed, but a retry: 200
    stored = _answer(client.get(f"/v1/shipments/{ids[0]}", headers=AUTH_A), ids)  # what was stored
    del stored[3]["created_at"]
    out.append(stored)
    return out


def test_the_fast_path_answers_every_case_as_the_route_does(
    db_url: str, client_for: Callable[..., TestClient], monkeypatch: pytest.MonkeyPatch
) -> None:
    served: list[int] = []
    answer = PlacementFastPath._answer

    def counting(self: PlacementFastPath, *args: Any) -> Any:
        served.append(1)
        return answer(self, *args)

    monkeypatch.setattr(PlacementFastPath, "_answer", counting)
    fast = _script(client_for(db_url))
    taken = len(served)
    if "?schema=" in db_url:  # a second fresh schema for the route's run
        base, _, schema = db_url.partition("?schema=")
        other = f"{base}?schema={schema}_route"
    else:
        other = db_url.replace("packing.db", "route.db")
    try:
        route = _script(client_for(other, fast_placements=False))
    finally:
        if "?schema=" in other:
            from tests.api.conftest import _drop_schema

            _drop_schema(other.partition("?schema=")[2])
    assert len(served) == taken, "with fast_placements=False the fast path served nothing"
    # the bodies that validate: a, b, the retry, the 409, the two too-large boxes (81 and 839.0), c,
    # another tenant's 404, the unknown and malformed ids, t1, t2, t3 and t1's retry
    assert taken == 14
    assert len(fast) == len(route)
    for n, (f, r) in enumerate(zip(fast, route, strict=True)):
        assert f == r, f"request {n}: fast path {f} != route {r}"
    statuses = [a[0] for a in fast]
    assert statuses[:3] == [201, 201, 200] and 400 in statuses and 413 in statuses and 415 in statuses


def test_a_look_ahead_placement_never_waits_for_the_lane_of_plain_ones(
    tmp_path: Path, client_for: Callable[..., TestClient]
) -> None:
    """Plain placements go through the lane (one thread on SQLite), look-ahead ones through the pool:
    with the lane held up, a plain placement waits and a look-ahead one is answered."""
    client = client_for(f"sqlite:///{tmp_path / 'lanes.db'}")
    ids = []
    for _ in range(2):
        created = client.post("/v1/shipments", json={"container": CONTAINER, "max_containers": 2}, headers=AUTH_A)
        assert created.status_code == 201
        ids.append(created.json()["id"])
    box = {"length": 30, "width": 20, "height": 10}
    release = threading.Event()
    held = client.app.state.placement_lane.submit(release.wait, 30)  # the lane's one thread, busy
    plain: list[int] = []
    waiting = threading.Thread(target=lambda: plain.append(client.post(
        f"/v1/shipments/{ids[0]}/placements", json={"box_id": "p", "size": box}, headers=AUTH_A).status_code))
    waiting.start()
    try:
        ahead = client.post(f"/v1/shipments/{ids[1]}/placements", headers=AUTH_A,
                            json={"box_id": "q", "size": box, "upcoming": [{"size": box}]})
        assert ahead.status_code == 201
        waiting.join(0.5)
        assert waiting.is_alive() and not plain  # still queued behind the held lane
    finally:
        release.set()
    waiting.join(10)
    assert plain == [201] and held.result() is True


def test_plain_placements_take_one_thread_on_sqlite_and_four_on_postgres(
    db_url: str, client_for: Callable[..., TestClient]
) -> None:
    lane = client_for(db_url).app.state.placement_lane
    assert lane._max_workers == (1 if db_url.startswith("sqlite:") else 4)
    assert client_for(db_url, placement_lane_threads=3).app.state.placement_lane._max_workers == 3
