"""Units and resolution over HTTP (issue 13, item 1): sizes in mm, cm or inches with decimals; a box
rounded up to whole cells, a container down; answers in cells and in the unit; bad values 422 with
nothing stored; a restarted service (a new app on the same store) answers the same grid."""

from __future__ import annotations

from collections.abc import Callable
from decimal import ROUND_CEILING, ROUND_FLOOR, Decimal
from typing import Any

import pytest
from fastapi.testclient import TestClient

from tests.api.helpers import AUTH_A, assert_problem


def create(client: TestClient, **body: Any) -> Any:
    r = client.post("/v1/shipments", json=body, headers=AUTH_A)
    assert r.status_code == 201, r.text
    return r.json()


def place(client: TestClient, sid: str, box_id: str, size: tuple[float, float, float], **extra: Any) -> Any:
    body = {"box_id": box_id, "size": dict(zip(("length", "width", "height"), size, strict=True)), **extra}
    return client.post(f"/v1/shipments/{sid}/placements", json=body, headers=AUTH_A)


def cells_up(size: float, resolution: float) -> int:
    return int((Decimal(repr(size)) / Decimal(repr(resolution))).to_integral_value(rounding=ROUND_CEILING))


def cells_down(size: float, resolution: float) -> int:
    return int((Decimal(repr(size)) / Decimal(repr(resolution))).to_integral_value(rounding=ROUND_FLOOR))


def test_millimetres_with_decimals_round_boxes_up_and_the_container_down(client: TestClient) -> None:
    s = create(client, container={"length": 1200.5, "width": 800, "height": 1500.9}, unit="mm", resolution=5)
    assert (s["unit"], s["resolution"]) == ("mm", 5)
    assert s["container"] == {"length": 1200.5, "width": 800, "height": 1500.9}  # as sent
    assert s["container_cells"] == {"length": 240, "width": 160, "height": 300}  # rounded down
    r = place(client, s["id"], "A", (300.2, 200, 150))
    assert r.status_code == 201, r.text
    p = r.json()
    assert sorted(p["extent"].values()) == [30, 40, 61]  # 300.2 mm is 61 cells of 5 mm: never smaller
    m = p["in_unit"]
    assert m["unit"] == "mm"
    assert m["extent"] == {k: 5 * v for k, v in p["extent"].items()}
    assert m["position"] == {k: 5 * v for k, v in p["position"].items()}
    second = place(client, s["id"], "B", (300, 200, 150)).json()
    assert second["in_unit"]["position"] == {k: 5 * v for k, v in second["position"].items()}


def test_decimal_arithmetic_is_exact(client: TestClient) -> None:
    # 12.3 / 0.1 in binary floating point is 122.99999999999999: the service must say 123
    s = create(client, container={"length": 12.3, "width": 12.3, "height": 12.3}, unit="mm", resolution=0.1)
    assert s["container_cells"] == {"length": 123, "width": 123, "height": 123}
    p = place(client, s["id"], "A", (12.3, 0.7, 0.30000000000000004)).json()
    assert sorted(p["extent"].values()) == [4, 7, 123]  # 0.30000000000000004 mm is a hair over 3 cells
    assert sorted(p["in_unit"]["extent"].values()) == [0.4, 0.7, 12.3]


def test_inches_default_to_one_centimetre_cells(client: TestClient) -> None:
    s = create(client, container={"length": 48, "width": 40, "height": 60}, unit="in")
    res = s["resolution"]
    assert res == pytest.approx(1 / 2.54, rel=1e-15)
    assert s["container_cells"] == {"length": 121, "width": 101, "height": 152}  # 121.92, 101.6, 152.4 cm
    p = place(client, s["id"], "A", (10, 10, 10)).json()
    assert sorted(p["extent"].values()) == [26, 26, 26]  # 25.4 cm
    assert p["in_unit"]["extent"]["x"] == pytest.approx(26 * res)


def test_centimetres_with_decimals(client: TestClient) -> None:
    s = create(client, container={"length": 80.7, "width": 45, "height": 45})
    assert s["container"]["length"] == 80.7 and s["container_cells"]["length"] == 80
    p = place(client, s["id"], "A", (10.01, 10, 10)).json()
    assert sorted(p["extent"].values()) == [10, 10, 11]
    assert p["in_unit"]["extent"] == p["extent"]


def test_a_retry_is_the_same_box_on_the_grid(client: TestClient) -> None:
    s = create(client, container={"length": 1200, "width": 800, "height": 1500}, unit="mm", resolution=10)
    first = place(client, s["id"], "A", (300.2, 200, 150))
    assert first.status_code == 201
    again = place(client, s["id"], "A", (300.9, 200, 150))  # the same 31 cells
    assert again.status_code == 200 and again.content == first.content
    other = place(client, s["id"], "A", (310.1, 200, 150))  # 32 cells: another box
    assert_problem(other, 409)


@pytest.mark.parametrize(
    ("body", "words"),
    [
        ({"container": {"length": 0.5, "width": 800, "height": 1500}, "unit": "mm"}, "less than one grid cell"),
        ({"container": {"length": 1200, "width": 800, "height": 1500}, "unit": "mm", "resolution": 0.01},
         "over the limit"),
        ({"container": {"length": 80, "width": 45, "height": 45}, "unit": "in", "resolution": 0.001},
         "coarser resolution"),
    ],
)
def test_containers_the_grid_cannot_hold_are_422_and_nothing_is_stored(
    client: TestClient, body: dict[str, Any], words: str
) -> None:
    before = client.get("/v1/shipments", headers=AUTH_A).json()["shipments"]
    problem = assert_problem(client.post("/v1/shipments", json=body, headers=AUTH_A), 422, "invalid-input")
    assert words in problem["detail"]
    assert client.get("/v1/shipments", headers=AUTH_A).json()["shipments"] == before


@pytest.mark.parametrize(
    "body",
    [
        {"unit": "m"},
        {"unit": "MM"},
        {"resolution": 0},
        {"resolution": -1},
        {"resolution": "5"},
        {"resolution": True},
    ],
)
def test_bad_units_and_resolutions_are_validation_errors(client: TestClient, body: dict[str, Any]) -> None:
    full = {"container": {"length": 1200, "width": 800, "height": 1500}, **body}
    assert_problem(client.post("/v1/shipments", json=full, headers=AUTH_A), 422, "validation-error")


def test_boxes_are_checked_in_cells(client: TestClient) -> None:
    s = create(client, container={"length": 1200, "width": 800, "height": 1500}, unit="mm", resolution=1)
    too_long = place(client, s["id"], "A", (2001, 10, 10))  # 2001 cells of 1 mm: over the side limit
    assert "over the limit" in assert_problem(too_long, 422, "invalid-input")["detail"]
    too_large = place(client, s["id"], "B", (1600, 1600, 1600))  # within the limit, larger than the container
    assert "does not fit" in assert_problem(too_large, 422, "invalid-input")["detail"]
    for bad in ({"length": 0, "width": 1, "height": 1}, {"length": -2.5, "width": 1, "height": 1}):
        r = client.post(f"/v1/shipments/{s['id']}/placements", json={"box_id": "C", "size": bad}, headers=AUTH_A)
        assert_problem(r, 422, "validation-error")
    assert client.get(f"/v1/shipments/{s['id']}", headers=AUTH_A).json()["boxes_placed"] == 0


def test_picks_orders_and_upcoming_use_the_grid(client: TestClient) -> None:
    s = create(client, container={"length": 100, "width": 100, "height": 100}, unit="mm", resolution=2.5)
    sid = s["id"]
    size = {"length": 20.1, "width": 20, "height": 20}  # 9 x 8 x 8 cells
    r = place(client, sid, "A", (20.1, 20, 20), upcoming=[{"size": size}])
    assert r.status_code == 201 and sorted(r.json()["extent"].values()) == [8, 8, 9]
    pick = client.post(f"/v1/shipments/{sid}/picks", json={"boxes": [{"box_id": "B", "size": size}]}, headers=AUTH_A)
    assert pick.status_code == 201 and sorted(pick.json()["in_unit"]["extent"].values()) == [20, 20, 22.5]
    order = {"boxes": [{"box_id": f"O{n}", "size": size} for n in range(3)], "sequence": "free", "dry_run": True}
    quote = client.post(f"/v1/shipments/{sid}/orders", json=order, headers=AUTH_A)
    assert quote.status_code == 200, quote.text
    assert all(sorted(p["in_unit"]["extent"].values()) == [20, 20, 22.5] for p in quote.json()["placements"])
    upcoming_too_long = place(client, sid, "C", (20, 20, 20), upcoming=[{"size": {**size, "length": 5001}}])
    assert "upcoming box #0" in assert_problem(upcoming_too_long, 422, "invalid-input")["detail"]


def test_a_restarted_service_answers_the_same_grid(
    db_url: str, client_for: Callable[..., TestClient]
) -> None:
    first = client_for(db_url)
    s = create(first, container={"length": 48.5, "width": 40, "height": 60}, unit="in", resolution=0.25)
    placed = place(first, s["id"], "A", (12.1, 10, 8)).json()
    again = client_for(db_url)  # another app on the same store: replays the log
    detail = again.get(f"/v1/shipments/{s['id']}", headers=AUTH_A).json()
    assert {k: detail[k] for k in ("container", "unit", "resolution", "container_cells")} == {
        "container": {"length": 48.5, "width": 40, "height": 60},
        "unit": "in",
        "resolution": 0.25,
        "container_cells": {"length": 194, "width": 160, "height": 240},
    }
    assert detail["placements"] == [placed]
    retry = place(again, s["id"], "A", (12.1, 10, 8))
    assert retry.status_code == 200 and retry.json() == placed
    assert sorted(placed["extent"].values()) == sorted(
        (cells_up(12.1, 0.25), cells_up(10, 0.25), cells_up(8, 0.25)))
    assert cells_down(48.5, 0.25) == 194


def test_idempotency_keys_see_the_default_unit_as_unsaid(client: TestClient) -> None:
    body = {"container": {"length": 80, "width": 45, "height": 45}}
    key = {**AUTH_A, "Idempotency-Key": '"units-key"'}
    first = client.post("/v1/shipments", json=body, headers=key)
    same = client.post("/v1/shipments", json={**body, "unit": "cm", "resolution": None}, headers=key)
    assert (first.status_code, same.status_code) == (201, 200) and same.json()["id"] == first.json()["id"]
    other = client.post("/v1/shipments", json={**body, "unit": "mm"}, headers=key)
    assert_problem(other, 422, "idempotency-key-reused")


def test_a_drawing_labels_the_sides_in_the_unit(client: TestClient) -> None:
    s = create(client, container={"length": 1200.5, "width": 800, "height": 1500}, unit="mm", resolution=20)
    assert place(client, s["id"], "A", (300, 200, 150)).status_code == 201
    svg = client.get(f"/v1/shipments/{s['id']}/containers/0/render.svg", headers=AUTH_A).text
    # the grid's sides (60 x 40 x 75 cells of 20 mm): what the drawing shows
    for label in ("length 1200 mm", "width 800 mm", "height 1500 mm"):
        assert label in svg
    plain = create(client, container={"length": 80, "width": 45, "height": 45})
    assert place(client, plain["id"], "A", (30, 20, 10)).status_code == 201
    assert "length 80<" in client.get(f"/v1/shipments/{plain['id']}/containers/0/render.svg", headers=AUTH_A).text


def test_container_types_are_measured_in_the_unit(client: TestClient) -> None:
    types = [
        {"name": "carton-s", "length": 400.5, "width": 300, "height": 200, "cost": 1.0},
        {"name": "carton-l", "length": 600, "width": 400, "height": 400, "cost": 2.5},
    ]
    s = create(client, container_types=types, unit="mm", resolution=10)
    got = {t["name"]: t for t in s["container_types"]}
    assert got["carton-s"]["cells"] == {"length": 40, "width": 30, "height": 20}  # 400.5 mm: 40 whole cells
    assert (got["carton-s"]["length"], got["carton-l"]["height"]) == (400, 400)  # as the grid has them
    p = place(client, s["id"], "A", (350, 250, 150.5)).json()  # 35 x 25 x 16 cells: the small carton holds it
    assert p["container_type"] == "carton-s"
    assert sorted(p["in_unit"]["extent"].values()) == [160, 250, 350]
    tiny = [{**types[0], "length": 5}, types[1]]
    problem = assert_problem(client.post("/v1/shipments", json={"container_types": tiny, "unit": "mm",
                                                                "resolution": 10}, headers=AUTH_A), 422)
    assert "less than one grid cell" in problem["detail"]
