"""Container types over HTTP (SQLite and PostgreSQL): carton selection online, a declared sequence, a free
order that minimises cost, each container's type in every answer, the replay of the log, bad values."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pytest
from fastapi.testclient import TestClient

from tests.api.helpers import AUTH_A, assert_problem
from tests.checker import GivenBox, replay

SMALL = {"name": "S", "length": 4, "width": 4, "height": 4, "cost": 1.0}
LARGE = {"name": "L", "length": 8, "width": 8, "height": 4, "max_weight": 100.0, "cost": 1.5}


def create(c: TestClient, **fields: Any) -> dict[str, Any]:
    body = {"container_types": [SMALL, LARGE], **fields}
    r = c.post("/v1/shipments", json=body, headers=AUTH_A)
    assert r.status_code == 201, r.text
    result: dict[str, Any] = r.json()
    return result


def box(box_id: str, sides: tuple[int, int, int], **extra: Any) -> dict[str, Any]:
    return {"box_id": box_id, "size": dict(zip(("length", "width", "height"), sides, strict=True)), **extra}


def checked(c: TestClient, sid: str, sent: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The log replayed by the checker, each container at its own type's size and payload."""
    body: dict[str, Any] = c.get(f"/v1/shipments/{sid}", headers=AUTH_A).json()
    types = {t["name"]: t for t in body["container_types"]}
    kinds = [(types[k]["length"], types[k]["width"], types[k]["height"], types[k]["max_weight"])
             for k in body["container_kinds"]]
    rows = [(p["container"], p["position"]["x"], p["position"]["y"], p["position"]["z"],
             p["extent"]["x"], p["extent"]["y"], p["extent"]["z"]) for p in body["placements"]]
    boxes = []
    for p in body["placements"]:
        s = sent[p["box_id"]]["size"]
        boxes.append(GivenBox(s["length"], s["width"], s["height"], weight=sent[p["box_id"]].get("weight", 0.0)))
        assert p["container_type"] == body["container_kinds"][p["container"]]
    replay((0, 0, 0), rows, max_containers=body["max_containers"], boxes=boxes, kinds=kinds)
    assert body["cost"] == pytest.approx(sum(types[k]["cost"] for k in body["container_kinds"]))
    return body


def test_a_new_container_is_the_cheapest_type_that_holds_the_box(client: TestClient) -> None:
    shipment = create(client)
    assert shipment["container"] == {"length": 8, "width": 8, "height": 4}  # the frame: the largest sides
    assert [t["name"] for t in shipment["container_types"]] == ["S", "L"]
    assert shipment["container_kinds"] == [] and shipment["cost"] == 0
    sid = shipment["id"]
    sent = {"a": box("a", (2, 2, 2)), "b": box("b", (6, 6, 2), vertical=["height"]), "c": box("c", (2, 2, 2))}
    answers = [client.post(f"/v1/shipments/{sid}/placements", json=b, headers=AUTH_A).json() for b in sent.values()]
    assert [(a["container"], a["container_type"]) for a in answers] == [(0, "S"), (1, "L"), (0, "S")]
    body = checked(client, sid, sent)
    assert body["container_kinds"] == ["S", "L"] and body["cost"] == 2.5
    assert client.get(f"/v1/shipments/{sid}/containers/1/render.svg", headers=AUTH_A).status_code == 200


def test_a_declared_sequence_comes_first(client: TestClient) -> None:
    sid = create(client, container_sequence=["L"])["id"]
    sent = {"a": box("a", (2, 2, 2))}
    r = client.post(f"/v1/shipments/{sid}/placements", json=sent["a"], headers=AUTH_A).json()
    assert r["container_type"] == "L"
    assert checked(client, sid, sent)["container_sequence"] == ["L"]


def test_a_free_order_minimises_the_cost(client: TestClient) -> None:
    """16 boxes of 2x2x4: four S cartons would cost 4, one L crate 1.5."""
    sid = create(client, max_containers=8)["id"]
    sent = {f"o{n}": box(f"o{n}", (2, 2, 4), vertical=["height"]) for n in range(16)}
    r = client.post(f"/v1/shipments/{sid}/orders", json={"boxes": list(sent.values()), "sequence": "free"},
                    headers=AUTH_A)
    assert r.status_code == 201, r.text
    assert r.json()["cost"] == 1.5 and r.json()["containers_used"] == 1
    assert {p["container_type"] for p in r.json()["placements"]} == {"L"}
    assert checked(client, sid, sent)["container_kinds"] == ["L"]


def test_types_and_weights_replay_in_a_new_process(db_url: str, client_for: Callable[..., TestClient]) -> None:
    first = client_for(db_url)
    sid = create(first, max_containers=3)["id"]
    sent = {"a": box("a", (6, 6, 2), weight=60.0, vertical=["height"])}
    assert first.post(f"/v1/shipments/{sid}/placements", json=sent["a"], headers=AUTH_A).json()["container_type"] == "L"
    again = client_for(db_url)
    sent["b"] = box("b", (6, 6, 2), weight=50.0, vertical=["height"])  # 110 kg: over L's 100 kg payload
    r = again.post(f"/v1/shipments/{sid}/placements", json=sent["b"], headers=AUTH_A).json()
    assert (r["container"], r["container_type"]) == (1, "L")
    body = checked(again, sid, sent)
    assert [load["weight"] for load in body["loads"]] == [60.0, 50.0]
    listed = again.get("/v1/shipments", headers=AUTH_A).json()["shipments"]
    assert [t["name"] for t in listed[0]["container_types"]] == ["S", "L"]


def test_an_idempotent_retry_with_types_is_the_same_shipment(client: TestClient) -> None:
    body = {"container_types": [SMALL, LARGE]}
    key = {**AUTH_A, "Idempotency-Key": "types-1"}
    first = client.post("/v1/shipments", json=body, headers=key)
    again = client.post("/v1/shipments", json=body, headers=key)
    assert (first.status_code, again.status_code) == (201, 200)
    assert again.json()["id"] == first.json()["id"]
    assert again.json()["container_types"] == first.json()["container_types"]
    other = client.post("/v1/shipments", json={"container_types": [SMALL, {**LARGE, "cost": 2}]}, headers=key)
    assert_problem(other, 422, "idempotency-key-reused")


@pytest.mark.parametrize(
    "body",
    [
        {"container": {"length": 4, "width": 4, "height": 4}, "container_types": [SMALL, LARGE]},
        {"container_types": [SMALL, {**LARGE, "name": "S"}]},
        {"container_types": [SMALL, LARGE], "container_sequence": ["M"]},
        {"container_types": [SMALL, LARGE], "container_sequence": ["S", "L"], "max_containers": 1},
        {"container_types": [SMALL, LARGE], "max_weight": 10},
        {"container": {"length": 4, "width": 4, "height": 4}, "container_sequence": ["S"]},
    ],
)
def test_inconsistent_types_are_422_invalid_input(client: TestClient, body: dict[str, Any]) -> None:
    assert_problem(client.post("/v1/shipments", json=body, headers=AUTH_A), 422, "invalid-input")
    assert client.get("/v1/shipments", headers=AUTH_A).json()["shipments"] == []


@pytest.mark.parametrize(
    "types",
    [
        [SMALL], [SMALL, {**LARGE, "length": 0}], [SMALL, {**LARGE, "cost": -1}], [SMALL, {**LARGE, "cost": "1"}],
        [SMALL, {k: v for k, v in LARGE.items() if k != "cost"}], [SMALL, {**LARGE, "max_weight": 0}],
        [SMALL, {**LARGE, "name": ""}], [SMALL, {**LARGE, "colour": "red"}],
    ],
)
def test_bad_container_types_are_422(client: TestClient, types: list[dict[str, Any]]) -> None:
    assert_problem(client.post("/v1/shipments", json={"container_types": types}, headers=AUTH_A), 422)


def test_neither_container_nor_types_is_answered_as_before(client: TestClient) -> None:
    body = assert_problem(client.post("/v1/shipments", json={}, headers=AUTH_A), 422, "validation-error")
    assert body["detail"] == "container: Field required"


def test_a_box_no_type_holds_is_422(client: TestClient) -> None:
    sid = create(client)["id"]
    r = client.post(f"/v1/shipments/{sid}/placements", json=box("big", (9, 2, 2)), headers=AUTH_A)
    assert "no container type holds" in assert_problem(r, 422, "invalid-input")["detail"]
    r = client.post(f"/v1/shipments/{sid}/placements", json=box("heavy", (6, 6, 2), weight=101.0, vertical=["height"]),
                    headers=AUTH_A)
    assert_problem(r, 422, "invalid-input")
    assert client.get(f"/v1/shipments/{sid}", headers=AUTH_A).json()["boxes_placed"] == 0
