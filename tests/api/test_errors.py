"""Every error is RFC 9457 problem+json: 400, 401, 404, 405, 409, 413, 415, 422; limits are settings."""

from __future__ import annotations

import json
from collections.abc import Iterator
from typing import Any

import pytest
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.api.helpers import AUTH_A, CONTAINER, assert_problem, new_shipment

JSON = {"Content-Type": "application/json", **AUTH_A}
BOX = {"box_id": "b", "size": {"length": 5, "width": 5, "height": 5}}


@pytest.mark.parametrize(
    "raw",
    [b"{", b"{'container': 1}", b"not json", b'{"container": {"length": 1,}}', b"\xff\xfe\x00garbage", b"",
     b'{"container": {"length": 1' + b"1" * 5000 + b', "width": 5, "height": 5}}', b"[" * 30000,
     b'{"container": ' + b'{"a": ' * 9000 + b"1" + b"}" * 9001],
)
def test_malformed_json_is_400(client: TestClient, raw: bytes) -> None:
    body = assert_problem(client.post("/v1/shipments", content=raw, headers=JSON), 400)
    assert body["type"].endswith("malformed-json")


def test_malformed_json_on_placements_is_400(client: TestClient) -> None:
    sid = new_shipment(client)["id"]
    assert_problem(client.post(f"/v1/shipments/{sid}/placements", content=b"[1,", headers=JSON), 400, "malformed-json")


@pytest.mark.parametrize(
    "headers",
    [{}, {"Authorization": "Bearer wrong"}, {"Authorization": "Basic a2V5LWE6"}, {"Authorization": "Bearer "},
     {"Authorization": "key-a"}, {"Authorization": "Bearer key-a extra"}],
)
def test_missing_or_wrong_key_is_401(client: TestClient, headers: dict[str, str]) -> None:
    for r in (
        client.post("/v1/shipments", json={"container": CONTAINER}, headers=headers),
        client.get("/v1/shipments/" + "0" * 32, headers=headers),
        client.get("/v1/policies", headers=headers),
        client.post("/v1/shipments", content=b"{bad", headers={**headers, "Content-Type": "application/json"}),
    ):
        body = assert_problem(r, 401, "unauthorized")
        assert r.headers["www-authenticate"].startswith("Bearer")
        assert "key-a" not in json.dumps(body)


def test_401_comes_before_body_checks(client: TestClient) -> None:
    assert_problem(client.post("/v1/shipments", content=b"x", headers={"Content-Type": "text/plain"}), 401)


def test_unknown_route_and_wrong_method(client: TestClient) -> None:
    assert_problem(client.get("/nope"), 404, "not-found")
    assert_problem(client.get("/v1/nope", headers=AUTH_A), 404, "not-found")
    r = client.put("/v1/shipments", headers=AUTH_A)
    assert_problem(r, 405, "method-not-allowed")
    assert "POST" in r.headers["allow"]
    assert_problem(client.delete("/livez"), 405)


def test_body_over_the_limit_is_413_by_content_length(client: TestClient) -> None:
    big = json.dumps({"container": CONTAINER, "reference": "x" * 70_000}).encode()
    assert_problem(client.post("/v1/shipments", content=big, headers=JSON), 413, "payload-too-large")


def test_body_over_the_limit_is_413_when_streamed(client: TestClient) -> None:
    def chunks() -> Iterator[bytes]:
        yield b'{"container": {"length": 10, "width": 10, "height": 10}, "reference": "'
        for _ in range(80):
            yield b"x" * 1024
        yield b'"}'

    r = client.post("/v1/shipments", content=chunks(), headers=JSON)
    assert "content-length" not in r.request.headers
    assert_problem(r, 413, "payload-too-large")


def test_body_limit_is_a_setting(client_for: Any, db_url: str) -> None:
    c = client_for(db_url, max_body_bytes=300)
    assert new_shipment(c)["id"]
    body = json.dumps({"container": CONTAINER, "reference": "x" * 256}).encode()
    assert len(body) > 300
    assert_problem(c.post("/v1/shipments", content=body, headers=JSON), 413)


@pytest.mark.parametrize(
    "content_type", ["text/plain", "application/x-www-form-urlencoded", "multipart/form-data; boundary=x",
                     "application/xml", None],
)
def test_wrong_content_type_is_415(client: TestClient, content_type: str | None) -> None:
    headers = dict(AUTH_A)
    if content_type is not None:
        headers["Content-Type"] = content_type
    raw = json.dumps({"container": CONTAINER}).encode()
    assert_problem(client.post("/v1/shipments", content=raw, headers=headers), 415, "unsupported-media-type")


def test_json_with_charset_and_plus_json_are_accepted(client: TestClient) -> None:
    raw = json.dumps({"container": CONTAINER}).encode()
    for ct in ("application/json; charset=utf-8", "application/vnd.packing+json", "APPLICATION/JSON"):
        assert client.post("/v1/shipments", content=raw, headers={**AUTH_A, "Content-Type": ct}).status_code == 201


def test_integral_floats_are_the_integers_they_spell(client: TestClient) -> None:
    # JSON Schema counts 839.0 as an integer, and so does the service: echoed back as 839; a count
    # (max_containers) must be whole, a size may have decimals (a box is rounded up to whole cells)
    body = {"container": {"length": 80.0, "width": 45, "height": 4.5e1}, "max_containers": 2.0}
    r = client.post("/v1/shipments", json=body, headers=AUTH_A)
    assert r.status_code == 201, r.text
    assert r.json()["container"] == {"length": 80, "width": 45, "height": 45} and r.json()["max_containers"] == 2
    box = {"box_id": "f", "size": {"length": 839.0 / 20, "width": 10.0, "height": 10}}
    placed = client.post(f"/v1/shipments/{r.json()['id']}/placements", json=box, headers=AUTH_A)
    assert placed.status_code == 201, placed.text  # 41.95 cm: 42 cells of 1 cm
    assert sorted(placed.json()["extent"].values()) == [10, 10, 42]
    box = {"box_id": "g", "size": {"length": 20.0, "width": 10.0, "height": 10}}
    placed = client.post(f"/v1/shipments/{r.json()['id']}/placements", json=box, headers=AUTH_A)
    assert placed.status_code == 201 and placed.json()["extent"]["z"] in (10, 20)
    half = client.post("/v1/shipments", json={**body, "max_containers": 2.5}, headers=AUTH_A)
    assert_problem(half, 422, "validation-error")


@pytest.mark.parametrize(
    "body",
    [
        {},
        {"container": {"length": 80, "width": 45}},
        {"container": {"length": "80", "width": 45, "height": 45}},
        {"container": {"length": 80, "width": 45, "height": 45}, "unit": "furlong"},
        {"container": {"length": 80, "width": 45, "height": 45}, "unit": None},
        {"container": {"length": 80, "width": 45, "height": 45}, "resolution": 0},
        {"container": {"length": 80, "width": 45, "height": 45}, "resolution": -0.5},
        {"container": {"length": 80, "width": 45, "height": 45}, "resolution": "1"},
        {"container": {"length": True, "width": 45, "height": 45}},
        {"container": {"length": 0, "width": 45, "height": 45}},
        {"container": {"length": -1, "width": 45, "height": 45}},
        {"container": {"length": 80, "width": 45, "height": 45, "depth": 3}},
        {"container": CONTAINER, "policy": "best"},
        {"container": CONTAINER, "support": "glue"},
        {"container": CONTAINER, "max_containers": 0},
        {"container": CONTAINER, "max_containers": None},
        {"container": CONTAINER, "unknown": 1},
        {"container": CONTAINER, "reference": "x" * 257},
        {"container": CONTAINER, "reference": "line\nbreak"},
        {"container": CONTAINER, "reference": 5},
        {"container": [80, 45, 45]},
        [],
        "container",
        None,
        17,
    ],
)
def test_invalid_shipment_values_are_422(client: TestClient, body: Any) -> None:
    r = client.post("/v1/shipments", content=json.dumps(body).encode(), headers=JSON)
    problem = assert_problem(r, 422, "validation-error")
    assert problem["errors"] and all({"loc", "msg", "type"} == set(e) for e in problem["errors"])


@pytest.mark.parametrize(
    ("body", "suffix"),
    [
        ({"container": {"length": 2001, "width": 10, "height": 10}}, "invalid-input"),
        ({"container": {"length": 10, "width": 10, "height": 2001}}, "invalid-input"),
        ({"container": {"length": 10**30, "width": 10, "height": 10}}, "invalid-input"),
        ({"container": {"length": 2000, "width": 2000, "height": 10}, "max_containers": 65}, "invalid-input"),
        ({"container": CONTAINER, "policy": "packman"}, "model-unavailable"),
        ({"container": CONTAINER, "model": "packman-v1"}, "invalid-input"),
    ],
)
def test_limits_and_policy_rules_are_422(client: TestClient, body: dict[str, Any], suffix: str) -> None:
    assert_problem(client.post("/v1/shipments", json=body, headers=AUTH_A), 422, suffix)


def test_limits_are_settings(client_for: Any, db_url: str) -> None:
    c = client_for(db_url, max_side=100, max_cells=5000, max_containers=4)
    ok = {"container": {"length": 100, "width": 50, "height": 100}, "max_containers": 4}
    assert c.post("/v1/shipments", json=ok, headers=AUTH_A).status_code == 201
    for bad in (
        {"container": {"length": 101, "width": 10, "height": 10}},
        {"container": {"length": 100, "width": 51, "height": 10}},
        {"container": {"length": 10, "width": 10, "height": 10}, "max_containers": 5},
    ):
        assert_problem(c.post("/v1/shipments", json=bad, headers=AUTH_A), 422, "invalid-input")
    schema = c.get("/openapi.json").json()["components"]["schemas"]
    assert "at most 100 grid cells" in schema["Size"]["description"]
    assert "length x width <= 5000 cells" in schema["ShipmentCreate"]["properties"]["container"]["description"]
    assert schema["ShipmentCreate"]["properties"]["max_containers"]["maximum"] == 4


@pytest.mark.parametrize(
    "body",
    [
        {"size": {"length": 5, "width": 5, "height": 5}},
        {"box_id": 5, "size": {"length": 5, "width": 5, "height": 5}},
        {"box_id": "b", "size": {"length": 5, "width": 5}},
        {"box_id": "b", "size": {"length": 5, "width": 5, "height": "5"}},
        {"box_id": "b", "size": {"length": 0, "width": 5, "height": 5}},
        {"box_id": "b", "size": BOX["size"], "vertical": []},
        {"box_id": "b", "size": BOX["size"], "vertical": "height"},
        {"box_id": "b", "size": BOX["size"], "vertical": ["up"]},
        {"box_id": "b", "size": BOX["size"], "vertical": ["height"] * 4},
        {"box_id": "b", "size": BOX["size"], "colour": "red"},
        {"box_id": "\ud800", "size": BOX["size"]},
    ],
)
def test_invalid_placement_values_are_422_and_change_nothing(client: TestClient, body: Any) -> None:
    sid = new_shipment(client)["id"]
    r = client.post(f"/v1/shipments/{sid}/placements", content=json.dumps(body).encode(), headers=JSON)
    assert_problem(r, 422, "validation-error")
    assert client.get(f"/v1/shipments/{sid}", headers=AUTH_A).json()["boxes_placed"] == 0


def test_box_side_over_the_limit_is_422(client: TestClient) -> None:
    sid = new_shipment(client)["id"]
    for size in ({"length": 2001, "width": 1, "height": 1}, {"length": 1, "width": 1, "height": 10**40}):
        r = client.post(f"/v1/shipments/{sid}/placements", json={"box_id": "b", "size": size}, headers=AUTH_A)
        assert_problem(r, 422, "invalid-input")


SCALARS = (
    st.none() | st.booleans() | st.integers(-(10**20), 10**20)
    | st.floats(allow_nan=False, allow_infinity=False) | st.text(max_size=20)
)
JSON_VALUES = st.recursive(
    SCALARS,
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=10), inner, max_size=4),
    max_leaves=12,
)
FIELD_VALUES = st.one_of(JSON_VALUES, st.integers(-3, 2100), st.sampled_from(["length", "width", "height"]))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    box_id=FIELD_VALUES,
    size=st.one_of(JSON_VALUES, st.fixed_dictionaries({"length": FIELD_VALUES, "width": FIELD_VALUES,
                                                        "height": FIELD_VALUES})),
    vertical=st.one_of(JSON_VALUES, st.lists(FIELD_VALUES, max_size=4)),
)
def test_fuzzed_placements_never_5xx(client: TestClient, box_id: Any, size: Any, vertical: Any) -> None:
    sid = new_shipment(client, max_containers=2)["id"]
    body = {"box_id": box_id, "size": size, "vertical": vertical}
    r = client.post(f"/v1/shipments/{sid}/placements", json=body, headers=AUTH_A)
    assert r.status_code < 500, r.text
    if r.status_code >= 400:
        assert_problem(r, r.status_code)


def test_every_refusal_of_the_application_layer_has_its_problem_type() -> None:
    from service.api.problems import DOMAIN_PROBLEMS
    from service.packing import PackingError

    def subclasses(cls: type[PackingError]) -> set[type[PackingError]]:
        return {cls, *(s for sub in cls.__subclasses__() for s in subclasses(sub))}

    assert set(DOMAIN_PROBLEMS) == subclasses(PackingError) - {PackingError}
