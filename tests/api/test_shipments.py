"""/v1/shipments: create, get, close, delete, tenants — on SQLite and PostgreSQL."""

from __future__ import annotations

from datetime import datetime

import pytest
from fastapi.testclient import TestClient

from tests.api.helpers import AUTH_A, AUTH_B, CONTAINER, assert_problem, new_shipment

SHIPMENT_FIELDS = {
    "id", "reference", "container", "unit", "resolution", "container_cells", "max_containers", "policy", "model",
    "support", "containers_used", "boxes_placed", "fill", "closed", "created_at",
    # issue 13's additions: weights and container types
    "max_weight", "loads", "container_types", "container_sequence", "container_kinds", "cost",
}


def test_create_returns_the_contract_fields_with_defaults(client: TestClient) -> None:
    r = client.post("/v1/shipments", json={"container": CONTAINER}, headers=AUTH_A)
    assert r.status_code == 201
    assert r.headers["content-type"] == "application/json"
    body = r.json()
    assert set(body) == SHIPMENT_FIELDS
    assert body["container"] == CONTAINER and body["container_cells"] == CONTAINER
    assert (body["unit"], body["resolution"]) == ("cm", 1)
    assert (body["max_containers"], body["policy"], body["support"]) == (16, "forecast", "corners")
    assert body["model"] is None and body["reference"] is None
    assert (body["containers_used"], body["boxes_placed"], body["fill"], body["closed"]) == (0, 0, 0.0, False)
    created = datetime.fromisoformat(body["created_at"])
    assert created.utcoffset() is not None and created.utcoffset().total_seconds() == 0  # type: ignore[union-attr]
    assert len(body["id"]) == 32


@pytest.mark.parametrize(
    "policy",
    ["feature_score", "forecast", "walle", "walle_seed", "dbl", "hm", "first_fit", "floor_building", "column_building"],
)
@pytest.mark.parametrize("support", ["corners", "full", "none"])
def test_create_with_each_policy_and_support(client: TestClient, policy: str, support: str) -> None:
    body = new_shipment(client, policy=policy, support=support, max_containers=3, reference="PO-17 ü")
    assert (body["policy"], body["support"], body["max_containers"], body["reference"]) == (
        policy, support, 3, "PO-17 ü",
    )
    r = client.post(
        f"/v1/shipments/{body['id']}/placements",
        json={"box_id": "b1", "size": {"length": 10, "width": 10, "height": 10}},
        headers=AUTH_A,
    )
    assert r.status_code == 201, r.text
    if policy in ("feature_score", "forecast", "walle", "walle_seed"):  # forecast: feature_score's first decisions
        assert isinstance(r.json()["score"], float)
    else:
        assert r.json()["score"] is None


def test_get_returns_shipment_with_placements_in_seq_order(client: TestClient) -> None:
    sid = new_shipment(client)["id"]
    sent = []
    for n in range(5):
        r = client.post(
            f"/v1/shipments/{sid}/placements",
            json={"box_id": f"box-{n}", "size": {"length": 20, "width": 15, "height": 10 + n}},
            headers=AUTH_A,
        )
        assert r.status_code == 201
        sent.append(r.json())
    r = client.get(f"/v1/shipments/{sid}", headers=AUTH_A)
    assert r.status_code == 200
    body = r.json()
    assert set(body) == SHIPMENT_FIELDS | {"placements"}
    assert body["placements"] == sent
    assert [p["seq"] for p in body["placements"]] == [1, 2, 3, 4, 5]
    assert body["boxes_placed"] == 5 and body["containers_used"] == 1
    volume = sum(20 * 15 * (10 + n) for n in range(5))
    assert body["fill"] == pytest.approx(volume / (80 * 45 * 45))


def test_close_then_placements_are_409_and_repeats_still_answer(client: TestClient) -> None:
    sid = new_shipment(client)["id"]
    box = {"box_id": "x", "size": {"length": 5, "width": 5, "height": 5}}
    first = client.post(f"/v1/shipments/{sid}/placements", json=box, headers=AUTH_A)
    r = client.post(f"/v1/shipments/{sid}/close", headers=AUTH_A)
    assert r.status_code == 200
    assert set(r.json()) == SHIPMENT_FIELDS
    assert r.json()["closed"] is True and r.json()["boxes_placed"] == 1
    again = client.post(f"/v1/shipments/{sid}/close", headers=AUTH_A)
    assert again.status_code == 200 and again.json()["closed"] is True
    late = client.post(
        f"/v1/shipments/{sid}/placements", json={**box, "box_id": "y"}, headers=AUTH_A
    )
    assert_problem(late, 409, "shipment-closed")
    repeat = client.post(f"/v1/shipments/{sid}/placements", json=box, headers=AUTH_A)
    assert repeat.status_code == 200 and repeat.content == first.content
    assert client.get(f"/v1/shipments/{sid}", headers=AUTH_A).json()["boxes_placed"] == 1


def test_delete_then_everything_is_404(client: TestClient) -> None:
    sid = new_shipment(client)["id"]
    client.post(
        f"/v1/shipments/{sid}/placements",
        json={"box_id": "x", "size": {"length": 5, "width": 5, "height": 5}},
        headers=AUTH_A,
    )
    r = client.delete(f"/v1/shipments/{sid}", headers=AUTH_A)
    assert r.status_code == 204 and r.content == b""
    assert_problem(client.get(f"/v1/shipments/{sid}", headers=AUTH_A), 404, "not-found")
    assert_problem(client.delete(f"/v1/shipments/{sid}", headers=AUTH_A), 404)
    assert_problem(client.post(f"/v1/shipments/{sid}/close", headers=AUTH_A), 404)
    placed = client.post(
        f"/v1/shipments/{sid}/placements",
        json={"box_id": "x", "size": {"length": 5, "width": 5, "height": 5}},
        headers=AUTH_A,
    )
    assert_problem(placed, 404)


def test_another_tenants_shipment_is_404_and_unchanged(client: TestClient) -> None:
    sid = new_shipment(client)["id"]
    box = {"box_id": "x", "size": {"length": 5, "width": 5, "height": 5}}
    assert_problem(client.get(f"/v1/shipments/{sid}", headers=AUTH_B), 404, "not-found")
    assert_problem(client.post(f"/v1/shipments/{sid}/placements", json=box, headers=AUTH_B), 404)
    assert_problem(client.post(f"/v1/shipments/{sid}/close", headers=AUTH_B), 404)
    assert_problem(client.delete(f"/v1/shipments/{sid}", headers=AUTH_B), 404)
    mine = client.get(f"/v1/shipments/{sid}", headers=AUTH_A).json()
    assert mine["closed"] is False and mine["placements"] == []
    # tenant b's own shipment is visible to b only
    other = new_shipment(client, headers=AUTH_B)["id"]
    assert client.get(f"/v1/shipments/{other}", headers=AUTH_B).status_code == 200
    assert_problem(client.get(f"/v1/shipments/{other}", headers=AUTH_A), 404)


@pytest.mark.parametrize("bad_id", ["nope", "0" * 31, "A" * 32, "g" * 32, "0" * 33, "%00", "..%2F..", "é" * 32])
def test_malformed_ids_are_404(client: TestClient, bad_id: str) -> None:
    assert_problem(client.get(f"/v1/shipments/{bad_id}", headers=AUTH_A), 404)
    assert_problem(client.delete(f"/v1/shipments/{bad_id}", headers=AUTH_A), 404)


def test_unknown_well_formed_id_is_404(client: TestClient) -> None:
    assert_problem(client.get("/v1/shipments/" + "ab" * 16, headers=AUTH_A), 404, "not-found")


def test_open_mode_needs_no_key(client_for: object, db_url: str) -> None:
    make = client_for
    assert callable(make)
    c = make(db_url, api_keys=None)
    body = new_shipment(c, headers={})
    assert c.get(f"/v1/shipments/{body['id']}").status_code == 200
    # any Authorization header is ignored in open mode
    assert c.get(f"/v1/shipments/{body['id']}", headers={"Authorization": "Bearer whatever"}).status_code == 200
