"""Weights over HTTP (SQLite and PostgreSQL): payload, load bearing, fragile boxes, the containers'
weights and centres of gravity in the shipment's view, retries, replay, and bad values -> 422."""

from __future__ import annotations

import json
from collections.abc import Callable
from typing import Any

import pytest
from fastapi.testclient import TestClient

from tests.api.helpers import AUTH_A, assert_problem, new_shipment
from tests.checker import GivenBox, replay

JSON = {"Content-Type": "application/json", **AUTH_A}
SMALL = {"length": 20, "width": 10, "height": 10}


def size(length: int, width: int, height: int) -> dict[str, int]:
    return {"length": length, "width": width, "height": height}


def box(box_id: str, sides: tuple[int, int, int], **weights: Any) -> dict[str, Any]:
    return {"box_id": box_id, "size": size(*sides), **weights}


def given(b: dict[str, Any]) -> GivenBox:
    s = b["size"]
    max_load = 0.0 if b.get("fragile") else b.get("max_load")
    return GivenBox(s["length"], s["width"], s["height"], weight=b.get("weight") or 0.0, max_load=max_load)


def check_log(c: TestClient, sid: str, sent: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The shipment's log replayed by the checker with the boxes' weights and the payload."""
    body: dict[str, Any] = c.get(f"/v1/shipments/{sid}", headers=AUTH_A).json()
    rows = [
        (p["container"], p["position"]["x"], p["position"]["y"], p["position"]["z"],
         p["extent"]["x"], p["extent"]["y"], p["extent"]["z"])
        for p in body["placements"]
    ]
    boxes = [given(sent[p["box_id"]]) for p in body["placements"]]
    k = body["container"]
    replay((k["length"], k["width"], k["height"]), rows, max_containers=body["max_containers"], boxes=boxes,
           max_weight=body["max_weight"])
    return body


def test_a_shipment_without_weights_answers_as_before(client: TestClient) -> None:
    shipment = new_shipment(client)
    assert shipment["max_weight"] is None and shipment["loads"] == []
    sid = shipment["id"]
    assert client.post(f"/v1/shipments/{sid}/placements", json=box("a", (5, 5, 5)), headers=AUTH_A).status_code == 201
    assert client.get(f"/v1/shipments/{sid}", headers=AUTH_A).json()["loads"] == []


def test_weights_and_centre_of_gravity_in_the_view(client: TestClient) -> None:
    sid = new_shipment(client, container=SMALL, max_weight=100)["id"]
    sent = {"a": box("a", (4, 10, 10), weight=30, vertical=["height"]),
            "b": box("b", (4, 10, 10), weight=10, vertical=["height"])}
    for b in sent.values():
        assert client.post(f"/v1/shipments/{sid}/placements", json=b, headers=AUTH_A).status_code == 201
    body = check_log(client, sid, sent)
    assert body["max_weight"] == 100
    (load,) = body["loads"]
    assert load["container"] == 0 and load["weight"] == pytest.approx(40)
    expected_x = sum(
        sent[p["box_id"]]["weight"] * (p["position"]["x"] + p["extent"]["x"] / 2) for p in body["placements"]
    ) / 40
    assert load["centre_of_gravity"]["x"] == pytest.approx(expected_x)
    assert load["centre_of_gravity"]["z"] == pytest.approx(5)


def test_the_payload_opens_the_next_container(client: TestClient) -> None:
    sid = new_shipment(client, container=SMALL, max_weight=50, max_containers=2)["id"]
    sent = {f"p{n}": box(f"p{n}", (2, 2, 2), weight=20) for n in range(5)}
    answers = [client.post(f"/v1/shipments/{sid}/placements", json=b, headers=AUTH_A) for b in sent.values()]
    assert [r.status_code for r in answers[:4]] == [201] * 4
    assert [r.json()["container"] for r in answers[:4]] == [0, 0, 1, 1]
    problem = assert_problem(answers[4], 422, "no-feasible-position")
    assert "p4" in problem["detail"]
    body = check_log(client, sid, {k: v for k, v in sent.items() if k != "p4"})
    assert [load["weight"] for load in body["loads"]] == [40, 40]


def test_nothing_heavy_lands_on_a_fragile_box(client: TestClient) -> None:
    # the floor is one fragile tray; a second tray with max_load fits beside nothing, only on top
    sid = new_shipment(client, container=size(10, 10, 10), policy="floor_building", max_containers=1)["id"]
    sent = {"eggs": box("eggs", (10, 10, 2), weight=3, fragile=True, vertical=["height"]),
            "books": box("books", (5, 5, 5), weight=25)}
    assert client.post(f"/v1/shipments/{sid}/placements", json=sent["eggs"], headers=AUTH_A).status_code == 201
    r = client.post(f"/v1/shipments/{sid}/placements", json=sent["books"], headers=AUTH_A)
    assert_problem(r, 422, "no-feasible-position")
    light = box("feather", (5, 5, 5))  # weightless: it loads nothing
    assert client.post(f"/v1/shipments/{sid}/placements", json=light, headers=AUTH_A).status_code == 201
    check_log(client, sid, {"eggs": sent["eggs"], "feather": light})


@pytest.mark.parametrize("sequence", ["given", "free"])
def test_an_order_keeps_every_max_load(client: TestClient, sequence: str) -> None:
    sid = new_shipment(client, container=size(30, 20, 20), max_weight=400, max_containers=6)["id"]
    sent: dict[str, dict[str, Any]] = {}
    for n in range(40):
        sides = (4 + n % 5, 3 + n % 4, 2 + n % 6)
        extra: dict[str, Any] = {"weight": 2.0 + (n * 7) % 23}
        if n % 5 == 0:
            extra["fragile"] = True
        elif n % 3 == 0:
            extra["max_load"] = 10.0 + n % 7
        sent[f"o{n}"] = box(f"o{n}", sides, **extra)
    order = {"boxes": list(sent.values()), "sequence": sequence}
    r = client.post(f"/v1/shipments/{sid}/orders", json=order, headers=AUTH_A)
    assert r.status_code == 201, r.text
    assert len(r.json()["placements"]) == 40
    body = check_log(client, sid, sent)
    assert sum(load["weight"] for load in body["loads"]) == pytest.approx(sum(b["weight"] for b in sent.values()))


def test_a_retry_with_another_weight_is_another_box(client: TestClient) -> None:
    sid = new_shipment(client, container=SMALL)["id"]
    first = box("a", (2, 2, 2), weight=5)
    assert client.post(f"/v1/shipments/{sid}/placements", json=first, headers=AUTH_A).status_code == 201
    assert client.post(f"/v1/shipments/{sid}/placements", json=first, headers=AUTH_A).status_code == 200
    r = client.post(f"/v1/shipments/{sid}/placements", json={**first, "weight": 6}, headers=AUTH_A)
    assert "5 kg" in assert_problem(r, 409, "box-id-conflict")["detail"]
    r = client.post(f"/v1/shipments/{sid}/placements", json={**first, "fragile": True}, headers=AUTH_A)
    assert_problem(r, 409, "box-id-conflict")


def test_the_loads_are_rebuilt_from_the_log(db_url: str, client_for: Callable[..., TestClient]) -> None:
    """A new process (empty cache) replays weights and max_loads: it refuses what would overload."""
    first = client_for(db_url)
    sid = new_shipment(first, container=size(10, 10, 10), max_containers=1)["id"]
    base = box("base", (10, 10, 2), weight=1, max_load=10, vertical=["height"])
    assert first.post(f"/v1/shipments/{sid}/placements", json=base, headers=AUTH_A).status_code == 201
    again = client_for(db_url)
    assert again.post(f"/v1/shipments/{sid}/placements", json=box("ok", (10, 10, 2), weight=10, vertical=["height"]),
                      headers=AUTH_A).status_code == 201
    r = again.post(f"/v1/shipments/{sid}/placements", json=box("x", (10, 10, 2), weight=0.5), headers=AUTH_A)
    assert_problem(r, 422, "no-feasible-position")


@pytest.mark.parametrize(
    "bad",
    [
        {"weight": -1}, {"weight": "3"}, {"weight": True}, {"max_load": -0.1}, {"fragile": "yes"},
        {"weight": 1e6 + 1}, {"max_load": 2e6},
    ],
)
def test_bad_box_weights_are_422_and_change_nothing(client: TestClient, bad: dict[str, Any]) -> None:
    sid = new_shipment(client)["id"]
    for path, body in (
        ("placements", {**box("b", (5, 5, 5)), **bad}),
        ("orders", {"boxes": [{**box("b", (5, 5, 5)), **bad}]}),
        ("placements", {**box("b", (5, 5, 5)), "upcoming": [{"size": size(5, 5, 5), **bad}]}),
    ):
        r = client.post(f"/v1/shipments/{sid}/{path}", json=body, headers=AUTH_A)
        assert_problem(r, 422, "validation-error")
    assert client.get(f"/v1/shipments/{sid}", headers=AUTH_A).json()["boxes_placed"] == 0


@pytest.mark.parametrize("literal", [b"NaN", b"Infinity", b"-Infinity", b"1e999"])
def test_non_finite_weights_are_422(client: TestClient, literal: bytes) -> None:
    sid = new_shipment(client)["id"]
    raw = b'{"box_id": "b", "size": {"length": 5, "width": 5, "height": 5}, "weight": ' + literal + b"}"
    r = client.post(f"/v1/shipments/{sid}/placements", content=raw, headers=JSON)
    assert "finite" in assert_problem(r, 422, "validation-error")["detail"]
    raw = b'{"container": {"length": 5, "width": 5, "height": 5}, "max_weight": ' + literal + b"}"
    assert_problem(client.post("/v1/shipments", content=raw, headers=JSON), 422, "validation-error")


@pytest.mark.parametrize("max_weight", [0, -5, "10", False, 1e7])
def test_bad_payloads_are_422(client: TestClient, max_weight: Any) -> None:
    body = {"container": SMALL, "max_weight": max_weight}
    assert_problem(client.post("/v1/shipments", content=json.dumps(body), headers=JSON), 422, "validation-error")
    assert client.get("/v1/shipments", headers=AUTH_A).json()["shipments"] == []


def test_a_box_heavier_than_the_payload_is_422(client: TestClient) -> None:
    sid = new_shipment(client, container=SMALL, max_weight=50)["id"]
    r = client.post(f"/v1/shipments/{sid}/placements", json=box("anvil", (2, 2, 2), weight=51), headers=AUTH_A)
    assert "payload" in assert_problem(r, 422, "invalid-input")["detail"]
    order = {"boxes": [box("ok", (2, 2, 2), weight=1), box("anvil", (2, 2, 2), weight=51)]}
    r = client.post(f"/v1/shipments/{sid}/orders", json=order, headers=AUTH_A)
    assert "'anvil' weighs 51 kg" in assert_problem(r, 422, "invalid-input")["detail"]
    r = client.post(f"/v1/shipments/{sid}/placements",
                    json={**box("ok", (2, 2, 2)), "upcoming": [{"size": size(1, 1, 1), "weight": 99}]}, headers=AUTH_A)
    assert "upcoming box #0" in assert_problem(r, 422, "invalid-input")["detail"]
    assert client.get(f"/v1/shipments/{sid}", headers=AUTH_A).json()["boxes_placed"] == 0
