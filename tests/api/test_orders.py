"""POST /v1/shipments/{id}/orders on SQLite and PostgreSQL: whole orders in the given or a free
sequence, replayed through the independent checker in loading order; one transaction; dry runs;
idempotent retries (also concurrent ones); 409 for a box placed by another request; 413 / 422."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

import httpx
import pytest
from fastapi.testclient import TestClient

from service.engine import Box
from service.policies import make_policy
from tests.api.helpers import AUTH_A, Server, assert_problem, concurrently
from tests.api.test_placements import replay_log
from tests.api.test_seeing_ahead import as_tuple, box_in, episode, given, shipment
from training.evaluate import run_episode


def order(c: Any, sid: str, boxes: list[dict[str, Any]], **fields: Any) -> Any:
    return c.post(f"/v1/shipments/{sid}/orders", json={"boxes": boxes, **fields}, headers=AUTH_A)


def boxes_of(bs: tuple[Box, ...] | list[Box]) -> list[dict[str, Any]]:
    return [box_in(n, b) for n, b in enumerate(bs)]


def check_against_log(c: Any, sid: str, body: dict[str, Any], bs: tuple[Box, ...]) -> dict[str, Any]:
    """The response's placements are the log (in loading order), which replays through the checker."""
    loaded = [int(p["box_id"][1:]) for p in body["placements"]]
    shipment_body = replay_log(c, sid, [given(bs[n]) for n in loaded])
    assert shipment_body["placements"] == body["placements"]
    assert (shipment_body["containers_used"], shipment_body["fill"]) == (body["containers_used"], body["fill"])
    assert sorted(loaded + [int(u[1:]) for u in body["unplaced"]]) == list(range(len(bs)))
    return shipment_body


@pytest.mark.parametrize("sequence", ["given", "free"])
def test_an_order_loads_in_one_go_and_replays(client: TestClient, sequence: str) -> None:
    ep = episode()
    sid = shipment(client)
    r = order(client, sid, boxes_of(ep.boxes), sequence=sequence)
    assert r.status_code == 201, r.text
    body = r.json()
    assert set(body) == {"placements", "unplaced", "containers_used", "fill", "cost"}
    check_against_log(client, sid, body, ep.boxes)
    assert [p["seq"] for p in body["placements"]] == list(range(1, len(body["placements"]) + 1))
    expected, _ = run_episode(make_policy("feature_score"), ep, "corners", keep_placements=True,
                              mode=f"order-{sequence}")
    assert [as_tuple(p) for p in body["placements"]] == [
        (p.container, p.x, p.y, p.z, p.dx, p.dy, p.dz) for p in expected.placements
    ]
    if sequence == "given":
        assert [p["box_id"] for p in body["placements"]] == [f"b{n}" for n in expected.placed_indices]


def test_a_retry_answers_the_same_result_and_places_nothing(client: TestClient) -> None:
    ep = episode()
    sid = shipment(client)
    first = order(client, sid, boxes_of(ep.boxes), sequence="free")
    assert first.status_code == 201
    again = order(client, sid, list(reversed(boxes_of(ep.boxes))), sequence="free")
    assert again.status_code == 200 and again.json() == first.json()
    assert client.get(f"/v1/shipments/{sid}", headers=AUTH_A).json()["boxes_placed"] == len(first.json()["placements"])


def test_a_dry_run_is_the_plan_and_stores_nothing(client: TestClient) -> None:
    ep = episode()
    sid = shipment(client)
    quote = order(client, sid, boxes_of(ep.boxes), dry_run=True)
    assert quote.status_code == 200
    assert client.get(f"/v1/shipments/{sid}", headers=AUTH_A).json()["boxes_placed"] == 0
    real = order(client, sid, boxes_of(ep.boxes))
    assert real.status_code == 201 and real.json() == quote.json()


def test_a_box_placed_by_another_request_is_409_and_nothing_is_stored(client: TestClient) -> None:
    ep = episode()
    sid = shipment(client)
    boxes = boxes_of(ep.boxes)
    r = client.post(f"/v1/shipments/{sid}/placements", json=boxes[3], headers=AUTH_A)
    assert r.status_code == 201
    assert_problem(order(client, sid, boxes), 409)
    # also when two boxes of the order were placed one by one
    assert client.post(f"/v1/shipments/{sid}/placements", json=boxes[4], headers=AUTH_A).status_code == 201
    assert_problem(order(client, sid, boxes), 409)
    # and when a box of the order was placed with another size
    other = {**boxes[3], "size": {"length": 1, "width": 1, "height": 1}}
    assert_problem(order(client, sid, [other, boxes[0]]), 409)
    assert client.get(f"/v1/shipments/{sid}", headers=AUTH_A).json()["boxes_placed"] == 2


def test_bad_orders_are_refused_and_change_nothing(client: TestClient) -> None:
    sid = shipment(client)
    a = {"box_id": "a", "size": {"length": 3, "width": 3, "height": 3}}
    assert_problem(order(client, sid, []), 422)
    assert_problem(order(client, sid, [a, a]), 422)
    assert_problem(order(client, sid, [a], sequence="sideways"), 422)
    assert_problem(order(client, sid, [a], dry_run="yes"), 422)
    detail = assert_problem(order(client, sid, [a, {"box_id": "big", "size": {"length": 16, "width": 16,
                                                                                 "height": 16}}]), 422)["detail"]
    assert "'big'" in detail
    many = [{"box_id": f"x{i}", "size": {"length": 1, "width": 1, "height": 1}} for i in range(5001)]
    assert_problem(order(client, sid, many), 422)
    assert client.get(f"/v1/shipments/{sid}", headers=AUTH_A).json()["boxes_placed"] == 0


def test_the_orders_body_limit_holds_5000_boxes_and_other_routes_keep_theirs(client: TestClient) -> None:
    sid = shipment(client)
    # 5000 boxes with 100-character box_ids: far over 64 KiB, inside the orders limit
    boxes = [{"box_id": f"{i:0100d}", "size": {"length": 1, "width": 1, "height": 1}} for i in range(5000)]
    r = order(client, sid, boxes, dry_run=True, sequence="given")
    assert r.status_code == 200, r.text[:300]
    assert len(r.json()["placements"]) + len(r.json()["unplaced"]) == 5000
    # a body over the orders limit is 413
    huge = [{"box_id": f"{i:0128d}", "size": {"length": 1, "width": 1, "height": 1},
             "vertical": ["length", "width", "height"]} for i in range(5000)] * 3
    assert_problem(order(client, sid, huge), 413)
    # the 64 KiB limit stays on the other routes
    big_pick = {"boxes": [boxes[0]], "upcoming": [{"size": {"length": 1, "width": 1, "height": 1}}] * 2000}
    assert_problem(client.post(f"/v1/shipments/{sid}/picks", json=big_pick, headers=AUTH_A), 413)
    assert client.get(f"/v1/shipments/{sid}", headers=AUTH_A).json()["boxes_placed"] == 0


def test_concurrent_retries_of_one_order_commit_it_once(db_url: str, start_server: Callable[..., Server]) -> None:
    server = start_server(db_url)
    ep = episode()
    with httpx.Client(base_url=server.base, headers=AUTH_A, timeout=60) as c:
        sid = shipment(c)
        answers = concurrently(server, 6, lambda own: order(own, sid, boxes_of(ep.boxes), sequence="free"))
        assert sorted(r.status_code for r in answers) == [200] * 5 + [201], [r.text for r in answers]
        assert len({r.content for r in answers}) == 1
        check_against_log(c, sid, answers[0].json(), ep.boxes)


def test_kill_9_during_an_orders_commit_leaves_all_or_none(db_url: str, start_server: Callable[..., Server]) -> None:
    """The server is killed at several moments between the end of an order's planning (timed by a dry
    run on that very server) and its acknowledgement (timed once by a committed order), so that kills
    land in its commit; after a restart each order is in the log whole or not at all, an acknowledged
    one whole, and what is there is the plan exactly, replaying through the checker."""
    n_boxes = 3000
    boxes = [{"box_id": f"k{i}", "size": {"length": 5, "width": 5, "height": 5}} for i in range(n_boxes)]
    spec = {"container": {"length": 80, "width": 45, "height": 45}, "max_containers": 8, "policy": "first_fit"}
    server = start_server(db_url)

    def timed_dry_run(base: str) -> tuple[float, dict[str, Any]]:
        with httpx.Client(base_url=base, headers=AUTH_A, timeout=120) as c:
            sid = c.post("/v1/shipments", json=spec).json()["id"]
            order(c, sid, boxes[:50], dry_run=True)  # warm
            t0 = time.perf_counter()
            quote = order(c, sid, boxes, dry_run=True)
            assert quote.status_code == 200 and len(quote.json()["placements"]) == n_boxes
            return time.perf_counter() - t0, quote.json()

    plan_s, quote = timed_dry_run(server.base)
    with httpx.Client(base_url=server.base, headers=AUTH_A, timeout=120) as c:
        sid = c.post("/v1/shipments", json=spec).json()["id"]
        t0 = time.perf_counter()
        assert order(c, sid, boxes).status_code == 201
        commit_s = max(time.perf_counter() - t0 - plan_s, 0.01)
    outcomes: list[tuple[str, int | None]] = []
    for fraction in (-0.2, 0.3, 0.6, 0.9):
        plan_s, _ = timed_dry_run(server.base)
        with httpx.Client(base_url=server.base, headers=AUTH_A, timeout=120) as c:
            sid = c.post("/v1/shipments", json=spec).json()["id"]
        status: list[int | None] = [None]

        def send(sid: str = sid, status: list[int | None] = status, base: str = server.base) -> None:
            try:
                with httpx.Client(base_url=base, headers=AUTH_A, timeout=120) as own:
                    status[0] = order(own, sid, boxes).status_code
            except httpx.HTTPError:
                pass  # killed under us: never acknowledged

        sender = threading.Thread(target=send)
        sender.start()
        time.sleep(max(plan_s + fraction * commit_s, 0.0))
        server.kill9()
        sender.join()
        outcomes.append((sid, status[0]))
        server = start_server(db_url)
    with httpx.Client(base_url=server.base, headers=AUTH_A, timeout=120) as c:
        counts = []
        for sid, code in outcomes:
            body = c.get(f"/v1/shipments/{sid}").json()
            counts.append(body["boxes_placed"])
            assert body["boxes_placed"] in (0, n_boxes), (sid, code, body["boxes_placed"])
            if code == 201:
                assert body["boxes_placed"] == n_boxes
            if body["boxes_placed"]:
                assert [as_tuple(p) for p in body["placements"]] == [as_tuple(p) for p in quote["placements"]]
                replay_log(c, sid, [given(Box(5, 5, 5))] * n_boxes)
        print("kill -9 outcomes (boxes placed, status):", list(zip(counts, [s for _, s in outcomes], strict=True)))
