"""POST /v1/shipments/{id}/placements: the contract, idempotency, no-feasible-position, replay check."""

from __future__ import annotations

from typing import Any

import pytest
from fastapi.testclient import TestClient

from tests.api.helpers import AUTH_A, assert_problem, new_shipment
from tests.checker import GivenBox, replay

PLACEMENT_FIELDS = {
    "box_id", "seq", "container", "position", "extent", "orientation", "score", "in_unit", "container_type",
}
LETTER = {"l": "length", "w": "width", "h": "height"}


def place(c: TestClient, sid: str, box_id: str, size: tuple[int, int, int], **extra: Any) -> Any:
    body = {"box_id": box_id, "size": dict(zip(("length", "width", "height"), size, strict=True)), **extra}
    return c.post(f"/v1/shipments/{sid}/placements", json=body, headers=AUTH_A)


def replay_log(c: TestClient, sid: str, boxes: list[GivenBox], support: str = "corners") -> dict[str, Any]:
    body: dict[str, Any] = c.get(f"/v1/shipments/{sid}", headers=AUTH_A).json()
    placements = [
        (p["container"], p["position"]["x"], p["position"]["y"], p["position"]["z"],
         p["extent"]["x"], p["extent"]["y"], p["extent"]["z"])
        for p in body["placements"]
    ]
    replay(
        (body["container"]["length"], body["container"]["width"], body["container"]["height"]),
        placements, support=support, max_containers=body["max_containers"], boxes=boxes,
    )
    return body


def test_placement_body_is_the_contract(client: TestClient) -> None:
    sid = new_shipment(client)["id"]
    r = place(client, sid, "SKU-1", (30, 20, 10))
    assert r.status_code == 201
    body = r.json()
    assert set(body) == PLACEMENT_FIELDS
    assert body["box_id"] == "SKU-1" and body["seq"] == 1 and body["container"] == 0
    assert body["position"] == {"x": 0, "y": 0, "z": 0}
    extent = body["extent"]
    assert sorted((extent["x"], extent["y"], extent["z"])) == [10, 20, 30]
    # the orientation names which box dimension lies along x, y, z
    sides = {"length": 30, "width": 20, "height": 10}
    o = body["orientation"]
    assert len(o) == 3 and sorted(o) == ["h", "l", "w"]
    assert [sides[LETTER[ch]] for ch in o] == [extent["x"], extent["y"], extent["z"]]
    # 1 cm cells in cm: the same numbers in the unit
    assert body["in_unit"] == {"unit": "cm", "position": body["position"], "extent": extent}


def test_idempotent_box_id_returns_200_identical_body(client: TestClient) -> None:
    sid = new_shipment(client)["id"]
    first = place(client, sid, "A", (10, 20, 5), vertical=["height", "length"])
    assert first.status_code == 201
    place(client, sid, "B", (7, 7, 7))
    again = place(client, sid, "A", (10, 20, 5), vertical=["length", "height", "height"])
    assert again.status_code == 200
    assert again.content == first.content
    body = client.get(f"/v1/shipments/{sid}", headers=AUTH_A).json()
    assert [p["box_id"] for p in body["placements"]] == ["A", "B"]
    # from a fresh process-side cache too: a new app over the same database
    assert body["boxes_placed"] == 2


@pytest.mark.parametrize(
    ("size", "vertical"),
    [((10, 20, 6), None), ((20, 10, 5), None), ((10, 20, 5), ["height"]), ((10, 20, 5), ["length", "width"])],
)
def test_same_box_id_other_box_is_409_and_changes_nothing(
    client: TestClient, size: tuple[int, int, int], vertical: list[str] | None
) -> None:
    sid = new_shipment(client)["id"]
    assert place(client, sid, "A", (10, 20, 5)).status_code == 201
    extra = {"vertical": vertical} if vertical is not None else {}
    assert_problem(place(client, sid, "A", size, **extra), 409, "box-id-conflict")
    assert client.get(f"/v1/shipments/{sid}", headers=AUTH_A).json()["boxes_placed"] == 1


def test_no_feasible_position_is_422_and_state_unchanged(client: TestClient) -> None:
    sid = new_shipment(client, container={"length": 10, "width": 10, "height": 10}, max_containers=2)["id"]
    assert place(client, sid, "a", (10, 10, 6)).status_code == 201
    assert place(client, sid, "b", (10, 10, 6)).json()["container"] == 1
    before = client.get(f"/v1/shipments/{sid}", headers=AUTH_A).json()
    r = place(client, sid, "c", (10, 10, 6))
    body = assert_problem(r, 422)
    assert body["type"].endswith("no-feasible-position")
    after = client.get(f"/v1/shipments/{sid}", headers=AUTH_A).json()
    assert after == before
    # a box that still fits on top goes in; the refused box_id was not recorded
    assert place(client, sid, "c", (10, 10, 4)).status_code == 201


def test_box_larger_than_container_is_422(client: TestClient) -> None:
    sid = new_shipment(client, container={"length": 10, "width": 10, "height": 10})["id"]
    assert_problem(place(client, sid, "big", (11, 5, 5), vertical=["height"]), 422, "invalid-input")
    # lying down it would fit; only "this side up" forbids it
    assert place(client, sid, "big", (11, 5, 5)).status_code == 422
    assert place(client, sid, "ok", (10, 5, 5)).status_code == 201
    assert client.get(f"/v1/shipments/{sid}", headers=AUTH_A).json()["boxes_placed"] == 1


def test_this_side_up_keeps_height_vertical(client: TestClient) -> None:
    sid = new_shipment(client)["id"]
    for n in range(12):
        r = place(client, sid, f"b{n}", (40, 30, 20), vertical=["height"])
        assert r.status_code == 201
        assert r.json()["extent"]["z"] == 20
        assert r.json()["orientation"][2] == "h"


def test_a_full_shipment_replays_through_the_checker(client: TestClient) -> None:
    sid = new_shipment(client, max_containers=4)["id"]
    boxes: list[GivenBox] = []
    sizes = [(25, 15, 10), (40, 20, 15), (10, 10, 10), (30, 45, 20), (15, 25, 35), (20, 20, 20)]
    n = 0
    while True:
        size = sizes[n % len(sizes)]
        r = place(client, sid, f"box-{n}", size)
        if r.status_code == 422:
            assert r.json()["type"].endswith("no-feasible-position")
            break
        assert r.status_code == 201, r.text
        assert r.json()["seq"] == n + 1
        boxes.append(GivenBox(*size))
        n += 1
        assert n < 500
    body = replay_log(client, sid, boxes)
    assert body["containers_used"] == 4
    assert body["boxes_placed"] == n


def test_containers_open_in_order_and_stats_follow(client: TestClient) -> None:
    sid = new_shipment(client, container={"length": 10, "width": 10, "height": 10}, max_containers=3)["id"]
    for n in range(3):
        r = place(client, sid, f"full-{n}", (10, 10, 10))
        assert r.json()["container"] == n
    body = client.get(f"/v1/shipments/{sid}", headers=AUTH_A).json()
    assert body["containers_used"] == 3 and body["fill"] == pytest.approx(1.0)


def test_state_is_rebuilt_from_the_log_by_a_new_app(client_for: Any, db_url: str) -> None:
    first = client_for(db_url)
    sid = new_shipment(first)["id"]
    answers = [place(first, sid, f"b{n}", (20, 15, 10)).json() for n in range(6)]
    # a second app instance (empty cache) on the same database continues the same shipment
    second = client_for(db_url)
    r = place(second, sid, "b6", (20, 15, 10))
    assert r.status_code == 201 and r.json()["seq"] == 7
    assert place(second, sid, "b0", (20, 15, 10)).json() == answers[0]
    # and the first app catches up with what the second appended before deciding again
    r = place(first, sid, "b7", (20, 15, 10))
    assert r.json()["seq"] == 8
    replay_log(first, sid, [GivenBox(20, 15, 10)] * 8)


def test_box_id_accepts_printable_unicode_up_to_128(client: TestClient) -> None:
    sid = new_shipment(client)["id"]
    assert place(client, sid, "Ünïcødé box №1 📦", (5, 5, 5)).status_code == 201
    assert place(client, sid, "x" * 128, (5, 5, 5)).status_code == 201
    assert_problem(place(client, sid, "x" * 129, (5, 5, 5)), 422, "validation-error")
    assert_problem(place(client, sid, "", (5, 5, 5)), 422)
    assert_problem(place(client, sid, "tab\there", (5, 5, 5)), 422)
    assert_problem(place(client, sid, "nul\x00", (5, 5, 5)), 422)


def test_evicted_states_are_rebuilt_from_the_log(client_for: Any, db_url: str) -> None:
    # a 1 MiB budget holds about one shipment of 500 x 500 containers (1 MB of int32 heights each)
    c = client_for(db_url, state_cache_mb=1)
    big = {"length": 500, "width": 500, "height": 50}
    sids = [new_shipment(c, container=big, max_containers=2)["id"] for _ in range(3)]
    answers: dict[str, list[Any]] = {sid: [] for sid in sids}
    for n in range(4):
        for sid in sids:
            r = place(c, sid, f"b{n}", (250, 250, 20))
            assert r.status_code == 201 and r.json()["seq"] == n + 1
            answers[sid].append(r.json())
    packer = c.app.state.packer  # type: ignore[attr-defined]
    entries, used = packer.cache_info()
    assert entries < 3 and used <= 1024 * 1024 + 2 * 500 * 500 * 4
    for sid in sids:
        body = replay_log(c, sid, [GivenBox(250, 250, 20)] * 4)
        assert body["placements"] == answers[sid]
