"""Look-ahead placements and buffer picks over HTTP, on SQLite and PostgreSQL: every log replays
through the independent checker, the service decides as training.evaluate's modes do (the same
planners), retries answer the stored placement, bad input is 422 and changes nothing."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import httpx
from fastapi.testclient import TestClient

from service.engine import Box, ContainerSpec
from service.policies import make_policy
from tests.api.helpers import AUTH_A, Server, assert_problem, concurrently, new_shipment
from tests.api.test_placements import replay_log
from tests.checker import GivenBox
from training.datasets import Episode, cut_episodes
from training.evaluate import run_episode

SMALL = ContainerSpec(20, 15, 15)
SMALL_BODY = {"length": 20, "width": 15, "height": 15}


def episode() -> Episode:
    return next(iter(cut_episodes(1, seed=11, n_containers=2, container=SMALL, max_containers=4, min_side=3,
                                  max_side=8)))


def size(b: Box) -> dict[str, int]:
    return {"length": b.length, "width": b.width, "height": b.height}


def box_in(n: int, b: Box) -> dict[str, Any]:
    return {"box_id": f"b{n}", "size": size(b), "vertical": sorted(b.vertical)}


def upcoming_of(bs: tuple[Box, ...] | list[Box]) -> list[dict[str, Any]]:
    return [{"size": size(b), "vertical": sorted(b.vertical)} for b in bs]


def as_tuple(p: dict[str, Any]) -> tuple[int, ...]:
    return (p["container"], p["position"]["x"], p["position"]["y"], p["position"]["z"],
            p["extent"]["x"], p["extent"]["y"], p["extent"]["z"])


def shipment(c: Any) -> str:
    sid: str = new_shipment(c, container=SMALL_BODY, max_containers=4, policy="feature_score")["id"]
    return sid


def given(b: Box) -> GivenBox:
    return GivenBox(b.length, b.width, b.height, frozenset(b.vertical))


def test_lookahead_placements_replay_and_match_the_evaluation(client: TestClient) -> None:
    ep = episode()
    sid = shipment(client)
    for n, b in enumerate(ep.boxes):
        body = {**box_in(n, b), "upcoming": upcoming_of(ep.boxes[n + 1 : n + 6])}
        r = client.post(f"/v1/shipments/{sid}/placements", json=body, headers=AUTH_A)
        assert r.status_code == 201, r.text
    log = replay_log(client, sid, [given(b) for b in ep.boxes])["placements"]
    expected, _ = run_episode(make_policy("feature_score"), ep, "corners", keep_placements=True, mode="lookahead:5")
    assert [as_tuple(p) for p in log] == [(p.container, p.x, p.y, p.z, p.dx, p.dy, p.dz) for p in expected.placements]


def test_a_retried_placement_answers_the_stored_one_whatever_upcoming_says(client: TestClient) -> None:
    ep = episode()
    sid = shipment(client)
    first = client.post(f"/v1/shipments/{sid}/placements", json={**box_in(0, ep.boxes[0]),
                        "upcoming": upcoming_of(ep.boxes[1:4])}, headers=AUTH_A)
    assert first.status_code == 201
    for upcoming in ([], upcoming_of(ep.boxes[5:9]), [{"size": {"length": 99, "width": 99, "height": 99}}]):
        again = client.post(f"/v1/shipments/{sid}/placements", json={**box_in(0, ep.boxes[0]), "upcoming": upcoming},
                            headers=AUTH_A)
        assert again.status_code == 200 and again.content == first.content


def test_bad_upcoming_is_422_and_changes_nothing(client: TestClient) -> None:
    sid = shipment(client)
    url = f"/v1/shipments/{sid}/placements"
    box = {"box_id": "x", "size": {"length": 4, "width": 4, "height": 4}}
    too_many = [{"size": {"length": 2, "width": 2, "height": 2}}] * 33
    assert_problem(client.post(url, json={**box, "upcoming": too_many}, headers=AUTH_A), 422)
    upright_tall = {"size": {"length": 2, "width": 2, "height": 16}, "vertical": ["height"]}
    ok = {"size": {"length": 2, "width": 2, "height": 2}}
    detail = assert_problem(client.post(url, json={**box, "upcoming": [ok, upright_tall]}, headers=AUTH_A), 422,
                            "invalid-input")["detail"]
    assert "upcoming box #1" in detail and "2x2x16" in detail
    assert_problem(client.post(url, json={**box, "upcoming": [{"size": {"length": 0, "width": 1, "height": 1}}]},
                               headers=AUTH_A), 422)
    assert client.get(f"/v1/shipments/{sid}", headers=AUTH_A).json()["boxes_placed"] == 0
    # the same box with a fitting look-ahead is then placed as new
    r = client.post(url, json={**box, "upcoming": [ok, {**upright_tall, "vertical": ["length"]}]}, headers=AUTH_A)
    assert r.status_code == 201


def pick(c: Any, sid: str, boxes: list[dict[str, Any]], upcoming: list[dict[str, Any]] | None = None) -> Any:
    return c.post(f"/v1/shipments/{sid}/picks", json={"boxes": boxes, "upcoming": upcoming or []}, headers=AUTH_A)


def test_picks_from_a_buffer_replay_and_match_the_evaluation(client: TestClient) -> None:
    ep = episode()
    sid = shipment(client)
    arrivals = [box_in(n, b) for n, b in enumerate(ep.boxes)]
    buffer, rest = arrivals[:4], arrivals[4:]
    order: list[int] = []
    while buffer:
        r = pick(client, sid, buffer)
        assert r.status_code == 201, r.text
        chosen = r.json()["box_id"]
        assert chosen in {b["box_id"] for b in buffer}
        order.append(int(chosen[1:]))
        buffer = [b for b in buffer if b["box_id"] != chosen] + rest[:1]
        rest = rest[1:]
    assert sorted(order) == list(range(len(ep.boxes)))
    log = replay_log(client, sid, [given(ep.boxes[n]) for n in order])["placements"]
    expected, _ = run_episode(make_policy("feature_score"), ep, "corners", keep_placements=True, mode="buffer:4")
    assert list(expected.placed_indices) == order
    assert [as_tuple(p) for p in log] == [(p.container, p.x, p.y, p.z, p.dx, p.dy, p.dz) for p in expected.placements]


def test_a_retried_pick_is_200_with_the_placement_and_places_nothing(client: TestClient) -> None:
    ep = episode()
    sid = shipment(client)
    buffer = [box_in(n, b) for n, b in enumerate(ep.boxes[:5])]
    first = pick(client, sid, buffer)
    assert first.status_code == 201
    again = pick(client, sid, list(reversed(buffer)), upcoming_of(ep.boxes[6:9]))
    assert again.status_code == 200 and again.content == first.content
    assert client.get(f"/v1/shipments/{sid}", headers=AUTH_A).json()["boxes_placed"] == 1
    # a listed box_id placed before with another box is a conflict
    placed = first.json()["box_id"]
    other = {"box_id": placed, "size": {"length": 1, "width": 1, "height": 1}}
    assert_problem(pick(client, sid, [other, buffer[0] if buffer[0]["box_id"] != placed else buffer[1]]), 409)


def test_bad_picks_are_422_and_change_nothing(client: TestClient) -> None:
    sid = shipment(client)
    a = {"box_id": "a", "size": {"length": 3, "width": 3, "height": 3}}
    b = {"box_id": "b", "size": {"length": 2, "width": 3, "height": 3}}
    assert_problem(pick(client, sid, []), 422)
    assert_problem(pick(client, sid, [a, {**b, "box_id": "a"}]), 422)
    assert_problem(pick(client, sid, [{**a, "box_id": f"a{i}"} for i in range(33)]), 422)
    assert_problem(pick(client, sid, [a], [{"size": a["size"]}] * 33), 422)
    big = {"box_id": "big", "size": {"length": 16, "width": 16, "height": 16}}
    detail = assert_problem(pick(client, sid, [a, big]), 422, "invalid-input")["detail"]
    assert "'big'" in detail
    detail = assert_problem(pick(client, sid, [a], [{"size": big["size"]}]), 422, "invalid-input")["detail"]
    assert "upcoming box #0" in detail
    assert client.get(f"/v1/shipments/{sid}", headers=AUTH_A).json()["boxes_placed"] == 0


def test_a_pick_where_nothing_fits_is_no_feasible_position(client: TestClient) -> None:
    sid = new_shipment(client, container={"length": 2, "width": 2, "height": 2}, max_containers=1,
                       policy="feature_score")["id"]
    assert pick(client, sid, [{"box_id": "full", "size": {"length": 2, "width": 2, "height": 2}}]).status_code == 201
    small = [{"box_id": f"s{i}", "size": {"length": 1, "width": 1, "height": 1}} for i in range(3)]
    assert_problem(pick(client, sid, small), 422, "no-feasible-position")
    body = client.get(f"/v1/shipments/{sid}", headers=AUTH_A).json()
    assert body["boxes_placed"] == 1 and body["containers_used"] == 1


def test_concurrent_retries_of_one_pick_place_one_box(db_url: str, start_server: Callable[..., Server]) -> None:
    server = start_server(db_url)
    ep = episode()
    with httpx.Client(base_url=server.base, headers=AUTH_A, timeout=60) as c:
        sid = shipment(c)
        buffer = [box_in(n, b) for n, b in enumerate(ep.boxes[:8])]
        answers = concurrently(server, 8, lambda own: pick(own, sid, buffer))
        codes = sorted(r.status_code for r in answers)
        assert codes == [200] * 7 + [201], [r.text for r in answers]
        assert len({r.content for r in answers}) == 1
        detail = c.get(f"/v1/shipments/{sid}").json()
        assert detail["boxes_placed"] == 1
        chosen = int(answers[0].json()["box_id"][1:])
        replay_log(c, sid, [given(ep.boxes[chosen])])
