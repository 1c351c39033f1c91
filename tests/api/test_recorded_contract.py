"""One scripted run over every endpoint and every error the HTTP contract names, compared with a recording.

The recording (tests/api/recorded_contract.json) was made from the code before the application layer
moved out of service/api (issue 7); the same script must give the same answers afterwards, on both
backends. Per request it holds the status, the content type, the headers a client acts on
(Allow, Retry-After, WWW-Authenticate) and the body.

Normalised, because they differ run to run: shipment ids (numbered in order of appearance, in bodies
and in messages), created_at timestamps, model checksums, and the store's own error text. Kept out of
the recording on purpose, because other work changes them without changing this contract: the
default policy (every shipment here names its policy; the shipments that place boxes with WallE name
"walle_seed", the policy "walle" was until the packing-quality issue made "walle" scale-free), and
policy names beyond the five that existed when it was recorded (in /v1/policies, in the OpenAPI enum
and in the 422 message that lists them).

    PACKING_RECORD_CONTRACT=1 .venv/bin/python -m pytest tests/api/test_recorded_contract.py -k sqlite

rewrites the recording (only for a deliberate contract change; review the diff).
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from fastapi.testclient import TestClient

from service.app import create_app
from service.settings import Settings
from tests.api.helpers import AUTH_A, AUTH_B, CONTAINER, KEYS

RECORDING = Path(__file__).with_name("recorded_contract.json")
RECORDED_POLICIES = ("walle", "first_fit", "floor_building", "column_building", "packman")
"""The policies that existed when the recording was made; later ones are filtered out."""
JSON = {"Content-Type": "application/json", **AUTH_A}
KEPT_HEADERS = ("allow", "retry-after", "www-authenticate")
_ID = re.compile(r"\b[0-9a-f]{32}\b")


# -- the model served by policy "packman" -------------------------------------------------------------


def write_sum_model(models: Path, model_id: str) -> None:
    """A real ONNX Q-network stand-in (q = sum of a candidate's features), registered as the default."""
    pytest.importorskip("onnx")
    from onnx import TensorProto, helper

    n_features = 2 * 5 * 160 + 12  # PackMan's feature count, spelled out: the recording fixes it
    graph = helper.make_graph(
        [helper.make_node("ReduceSum", ["candidates", "axes"], ["q"], keepdims=0)],
        "sum-q",
        [helper.make_tensor_value_info("candidates", TensorProto.FLOAT, ["K", n_features])],
        [helper.make_tensor_value_info("q", TensorProto.FLOAT, ["K"])],
        [helper.make_tensor("axes", TensorProto.INT64, [1], [1])],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    folder = models / model_id
    folder.mkdir(parents=True)
    data = model.SerializeToString()
    (folder / "model.onnx").write_bytes(data)
    manifest = {"name": "packman", "version": "t1", "created": "2026-01-01T00:00:00+00:00",
                "file": "model.onnx", "sha256": hashlib.sha256(data).hexdigest(), "reduction": "max", "k": 4}
    (folder / "manifest.json").write_text(json.dumps(manifest))
    (models / "registry.json").write_text(json.dumps({"default": model_id, "models": [model_id]}))


# -- normalisation ------------------------------------------------------------------------------------


class Normaliser:
    """Replaces what legitimately differs between runs with stable placeholders."""

    def __init__(self) -> None:
        self.ids: dict[str, str] = {}

    def text(self, value: str) -> str:
        return _ID.sub(self._id, value)

    def _id(self, match: re.Match[str]) -> str:
        return self.ids.setdefault(match.group(0), f"<shipment-{len(self.ids) + 1}>")

    def value(self, value: Any, key: str | None = None) -> Any:
        if isinstance(value, dict):
            return {k: self.value(v, k) for k, v in value.items()}
        if isinstance(value, list):
            return [self.value(v) for v in value]
        if isinstance(value, str):
            if key == "created_at":
                return "<timestamp>"
            if key == "sha256":
                return "<sha256>"
            return self.text(value)
        return value


def _policy_choice(body: dict[str, Any]) -> dict[str, Any]:
    """A 422 on the `policy` field lists every policy name: keep the fact, not the list."""
    for error in body.get("errors", []):
        if error["loc"][-1:] == ["policy"] and error["type"] == "literal_error":
            body["detail"] = body["detail"].replace(error["msg"], "<one of the policy names>")
            error["msg"] = "<one of the policy names>"
    return body


def _policies(body: dict[str, Any]) -> dict[str, Any]:
    body["policies"] = [p for p in body["policies"] if p["name"] in RECORDED_POLICIES]
    return body


def _openapi(schema: dict[str, Any]) -> dict[str, Any]:
    policy = schema["components"]["schemas"]["ShipmentCreate"]["properties"]["policy"]
    policy.pop("default", None)
    policy["enum"] = sorted(set(policy["enum"]) & set(RECORDED_POLICIES))
    return schema


def _store_down(body: dict[str, Any]) -> dict[str, Any]:
    """The store's own error text (the driver's message) is not part of the contract."""
    if "store" in body.get("reasons", {}):
        body["reasons"]["store"] = "<store error>"
        body["detail"] = re.sub(r"store: [^;]*", "store: <store error>", body["detail"])
    return body


_METRIC_LINES = re.compile(
    r"^(packing_placements_total|packing_rejections_total|packing_live_shipments|packing_live_state_bytes"
    r"|packing_http_request_duration_seconds_count)[{ ]"
)


def _metrics(text: str) -> list[str]:
    # /readyz is polled until ready, a number of times that varies run to run
    return [
        line for line in text.splitlines()
        if _METRIC_LINES.match(line) and 'route="/readyz"' not in line
    ]


# -- the script ---------------------------------------------------------------------------------------


class Recorder:
    def __init__(self) -> None:
        self.norm = Normaliser()
        self.steps: list[dict[str, Any]] = []

    def __call__(
        self,
        step: str,
        response: httpx.Response,
        view: Callable[[Any], Any] | None = None,
    ) -> httpx.Response:
        ctype = response.headers.get("content-type", "")
        entry: dict[str, Any] = {
            "step": step,
            "request": f"{response.request.method} {self.norm.text(response.request.url.path)}",
            "status": response.status_code,
            "content_type": ctype,
            "headers": {h: response.headers[h] for h in KEPT_HEADERS if h in response.headers},
        }
        if "json" in ctype:
            body = response.json()
            entry["body"] = self.norm.value(view(body) if view else body)
        elif ctype.startswith("text/plain"):
            entry["body"] = _metrics(response.text) if view is None else view(response.text)
        else:
            entry["body_bytes"] = len(response.content) if response.content else 0
        self.steps.append(entry)
        return response


def box(box_id: str, size: tuple[int, int, int], vertical: list[str] | None = None) -> dict[str, Any]:
    body: dict[str, Any] = {"box_id": box_id, "size": dict(zip(("length", "width", "height"), size, strict=True))}
    if vertical is not None:
        body["vertical"] = vertical
    return body


def script(c: TestClient, down: TestClient, open_mode: TestClient) -> list[dict[str, Any]]:
    rec = Recorder()
    # -- probes and the policy list
    rec("livez", c.get("/livez"))
    rec("readyz", c.get("/readyz"))
    rec("policies", c.get("/v1/policies", headers=AUTH_A), _policies)
    rec("docs", c.get("/docs"), lambda _: None)

    # -- shipments, one per policy kind; every one names its policy
    walle = rec("create walle", c.post("/v1/shipments", headers=AUTH_A, json={
        "container": CONTAINER, "max_containers": 3, "policy": "walle_seed", "reference": "PO-1 ü"})).json()["id"]
    small = rec("create first_fit full", c.post("/v1/shipments", headers=AUTH_A, json={
        "container": {"length": 10, "width": 10, "height": 10}, "max_containers": 2, "policy": "first_fit",
        "support": "full"})).json()["id"]
    floor = rec("create floor_building none", c.post("/v1/shipments", headers=AUTH_A, json={
        "container": {"length": 30, "width": 20, "height": 20}, "policy": "floor_building",
        "support": "none"})).json()["id"]
    column = rec("create column_building", c.post("/v1/shipments", headers=AUTH_A, json={
        "container": {"length": 30, "width": 20, "height": 20}, "policy": "column_building"})).json()["id"]
    packman = rec("create packman default model", c.post("/v1/shipments", headers=AUTH_A, json={
        "container": CONTAINER, "max_containers": 2, "policy": "packman"})).json()["id"]
    rec("create packman named model", c.post("/v1/shipments", headers=AUTH_A, json={
        "container": CONTAINER, "policy": "packman", "model": "packman-t1"}))

    # -- placements: 201, idempotent 200, 409 box-id conflict, vertical forms
    place = "/v1/shipments/{}/placements".format
    sizes = [(25, 15, 10), (40, 20, 15), (10, 10, 10), (30, 45, 20), (15, 25, 35), (20, 20, 20)]
    for n, size in enumerate(sizes):
        rec(f"walle place {n}", c.post(place(walle), headers=AUTH_A, json=box(f"w{n}", size)))
    rec("walle this side up", c.post(place(walle), headers=AUTH_A, json=box("up", (40, 30, 20), ["height"])))
    rec("walle two up", c.post(place(walle), headers=AUTH_A, json=box("two", (10, 20, 5), ["height", "length"])))
    rec("walle repeat is 200", c.post(place(walle), headers=AUTH_A,
                                      json=box("two", (10, 20, 5), ["length", "height", "height"])))
    rec("walle repeat other size is 409", c.post(place(walle), headers=AUTH_A, json=box("two", (10, 20, 6))))
    rec("walle repeat other vertical is 409", c.post(place(walle), headers=AUTH_A,
                                                     json=box("two", (10, 20, 5), ["height"])))
    for n in range(4):
        rec(f"floor place {n}", c.post(place(floor), headers=AUTH_A, json=box(f"f{n}", (12, 9, 7 + n))))
        rec(f"column place {n}", c.post(place(column), headers=AUTH_A, json=box(f"c{n}", (12, 9, 7 + n))))
    for n in range(8):
        rec(f"packman place {n}", c.post(place(packman), headers=AUTH_A, json=box(f"p{n}", sizes[n % 6])))

    # -- no feasible position (state unchanged), a box too large, a side over the limit
    rec("small place a", c.post(place(small), headers=AUTH_A, json=box("a", (10, 10, 6))))
    rec("small place b opens container 1", c.post(place(small), headers=AUTH_A, json=box("b", (10, 10, 6))))
    rec("small no feasible position", c.post(place(small), headers=AUTH_A, json=box("c", (10, 10, 6))))
    rec("small too large this side up", c.post(place(small), headers=AUTH_A,
                                               json=box("big", (11, 5, 5), ["height"])))
    rec("small side over the limit", c.post(place(small), headers=AUTH_A, json=box("huge", (2001, 1, 1))))
    rec("small after refusals", c.get(f"/v1/shipments/{small}", headers=AUTH_A))
    rec("small the refused box_id is free", c.post(place(small), headers=AUTH_A, json=box("c", (10, 10, 4))))

    # -- reads, tenants, close, delete
    rec("get walle", c.get(f"/v1/shipments/{walle}", headers=AUTH_A))
    rec("get packman", c.get(f"/v1/shipments/{packman}", headers=AUTH_A))
    rec("other tenant get", c.get(f"/v1/shipments/{walle}", headers=AUTH_B))
    rec("other tenant place", c.post(place(walle), headers=AUTH_B, json=box("x", (5, 5, 5))))
    rec("other tenant close", c.post(f"/v1/shipments/{walle}/close", headers=AUTH_B))
    rec("other tenant delete", c.delete(f"/v1/shipments/{walle}", headers=AUTH_B))
    rec("close walle", c.post(f"/v1/shipments/{walle}/close", headers=AUTH_A))
    rec("close walle again", c.post(f"/v1/shipments/{walle}/close", headers=AUTH_A))
    rec("closed takes no new box", c.post(place(walle), headers=AUTH_A, json=box("late", (5, 5, 5))))
    rec("closed still answers a repeat", c.post(place(walle), headers=AUTH_A, json=box("w0", sizes[0])))
    rec("closed repeat other box is 409", c.post(place(walle), headers=AUTH_A, json=box("w0", (5, 5, 5))))
    rec("delete small", c.delete(f"/v1/shipments/{small}", headers=AUTH_A))
    rec("deleted get", c.get(f"/v1/shipments/{small}", headers=AUTH_A))
    rec("deleted delete", c.delete(f"/v1/shipments/{small}", headers=AUTH_A))
    rec("deleted close", c.post(f"/v1/shipments/{small}/close", headers=AUTH_A))
    rec("deleted place", c.post(place(small), headers=AUTH_A, json=box("a", (10, 10, 6))))
    rec("malformed id", c.get("/v1/shipments/NOPE", headers=AUTH_A))
    rec("malformed id delete", c.delete("/v1/shipments/" + "g" * 32, headers=AUTH_A))
    rec("unknown id", c.get("/v1/shipments/" + "ab" * 16, headers=AUTH_A))

    # -- 400, 401, 404, 405, 413, 415
    rec("malformed json", c.post("/v1/shipments", content=b"{", headers=JSON))
    rec("empty body", c.post("/v1/shipments", content=b"", headers=JSON))
    rec("malformed json placement", c.post(place(floor), content=b"[1,", headers=JSON))
    rec("content-length not a number", c.get("/livez", headers={"Content-Length": "abc"}))
    rec("no key", c.post("/v1/shipments", json={"container": CONTAINER, "policy": "walle"}))
    rec("wrong key", c.get("/v1/policies", headers={"Authorization": "Bearer wrong"}))
    rec("basic auth", c.get(f"/v1/shipments/{floor}", headers={"Authorization": "Basic a2V5LWE6"}))
    rec("401 before 415", c.post("/v1/shipments", content=b"x", headers={"Content-Type": "text/plain"}))
    rec("unknown route", c.get("/nope"))
    rec("unknown v1 route", c.get("/v1/nope", headers=AUTH_A))
    rec("wrong method", c.put("/v1/shipments", headers=AUTH_A))
    rec("wrong method probe", c.delete("/livez"))
    big = json.dumps({"container": CONTAINER, "policy": "walle", "reference": "x" * 70_000}).encode()
    rec("too large by content-length", c.post("/v1/shipments", content=big, headers=JSON))

    def chunks() -> Iterator[bytes]:
        yield b'{"container": {"length": 10, "width": 10, "height": 10}, "policy": "walle", "reference": "'
        for _ in range(80):
            yield b"x" * 1024
        yield b'"}'

    rec("too large streamed", c.post("/v1/shipments", content=chunks(), headers=JSON))
    raw = json.dumps({"container": CONTAINER, "policy": "walle"}).encode()
    rec("text/plain body", c.post("/v1/shipments", content=raw, headers={**AUTH_A, "Content-Type": "text/plain"}))
    rec("untyped body", c.post("/v1/shipments", content=raw, headers=AUTH_A))
    rec("plus-json accepted", c.post("/v1/shipments", content=raw,
                                     headers={**AUTH_A, "Content-Type": "application/vnd.packing+json"}))

    # -- 422: validation, limits, policy and model rules
    invalid: list[tuple[str, Any]] = [
        ("missing container", {"policy": "walle"}),
        ("side as string", {"container": {"length": "80", "width": 45, "height": 45}, "policy": "walle"}),
        ("side as float", {"container": {"length": 80.0, "width": 45, "height": 45}, "policy": "walle"}),
        ("side zero", {"container": {"length": 0, "width": 45, "height": 45}, "policy": "walle"}),
        ("unknown field", {"container": CONTAINER, "policy": "walle", "colour": "red"}),
        ("unknown policy", {"container": CONTAINER, "policy": "best"}),
        ("unknown support", {"container": CONTAINER, "policy": "walle", "support": "glue"}),
        ("max_containers zero", {"container": CONTAINER, "policy": "walle", "max_containers": 0}),
        ("reference too long", {"container": CONTAINER, "policy": "walle", "reference": "x" * 257}),
        ("reference control char", {"container": CONTAINER, "policy": "walle", "reference": "a\nb"}),
        ("not an object", [1, 2]),
        ("container side over the limit", {"container": {"length": 2001, "width": 10, "height": 10},
                                           "policy": "walle"}),
        ("footprint over the limit", {"container": {"length": 1001, "width": 1000, "height": 10},
                                      "policy": "walle"}),
        ("max_containers over the limit", {"container": CONTAINER, "policy": "walle", "max_containers": 65}),
        ("model for a heuristic", {"container": CONTAINER, "policy": "first_fit", "model": "packman-t1"}),
        ("unknown model", {"container": CONTAINER, "policy": "packman", "model": "packman-nope"}),
    ]
    for step, body in invalid:
        rec(step, c.post("/v1/shipments", content=json.dumps(body).encode(), headers=JSON), _policy_choice)
    bad_boxes: list[tuple[str, Any]] = [
        ("box without id", {"size": {"length": 5, "width": 5, "height": 5}}),
        ("box id not a string", {"box_id": 5, "size": {"length": 5, "width": 5, "height": 5}}),
        ("box id too long", box("x" * 129, (5, 5, 5))),
        ("box id with a tab", box("a\tb", (5, 5, 5))),
        ("box side missing", {"box_id": "b", "size": {"length": 5, "width": 5}}),
        ("vertical empty", box("b", (5, 5, 5), [])),
        ("vertical a string", {"box_id": "b", "size": {"length": 5, "width": 5, "height": 5}, "vertical": "height"}),
        ("vertical unknown", box("b", (5, 5, 5), ["up"])),
        ("vertical too many", box("b", (5, 5, 5), ["height"] * 4)),
    ]
    for step, body in bad_boxes:
        rec(step, c.post(place(floor), content=json.dumps(body).encode(), headers=JSON))
    rec("floor after refusals", c.get(f"/v1/shipments/{floor}", headers=AUTH_A))

    # -- the store unavailable, open mode
    rec("store down readyz", down.get("/readyz"), _store_down)
    rec("store down create", down.post("/v1/shipments", headers=AUTH_A,
                                       json={"container": CONTAINER, "policy": "walle"}))
    rec("store down get", down.get("/v1/shipments/" + "ab" * 16, headers=AUTH_A))
    rec("store down policies", down.get("/v1/policies", headers=AUTH_A), _policies)
    made = rec("open mode create", open_mode.post("/v1/shipments", json={"container": CONTAINER,
                                                                          "policy": "walle_seed"})).json()
    rec("open mode place", open_mode.post(place(made["id"]), json=box("o", (5, 5, 5)),
                                          headers={"Authorization": "Bearer anything"}))
    rec("open mode get", open_mode.get(f"/v1/shipments/{made['id']}"))

    # -- the documents, and the metrics the run left
    rec("openapi", c.get("/openapi.json"), _openapi)
    rec("metrics", c.get("/metrics"))
    return rec.steps


@pytest.fixture
def recording_run(client_for: Callable[..., TestClient], db_url: str, tmp_path: Path) -> list[dict[str, Any]]:
    models = tmp_path / "models"
    write_sum_model(models, "packman-t1")
    c = client_for(db_url, models_dir=models, max_cells=1_000_000)
    open_mode = client_for(f"sqlite:///{tmp_path / 'open.db'}", api_keys=None)
    # a store that can never open: the parent directory of its file does not exist
    down_app = create_app(Settings(database_url=f"sqlite:///{tmp_path / 'no-such-dir' / 'x.db'}", api_keys=KEYS,
                                   models_dir=tmp_path / "no-models"))
    with TestClient(down_app, raise_server_exceptions=False) as down:
        assert down_app.state.kernels_warm.wait(60)  # so that /readyz fails on the store alone
        return script(c, down, open_mode)


def test_answers_match_the_recording(recording_run: list[dict[str, Any]], db_url: str) -> None:
    if os.environ.get("PACKING_RECORD_CONTRACT") and db_url.startswith("sqlite"):
        RECORDING.write_text(json.dumps(recording_run, indent=1, ensure_ascii=False) + "\n")
    recorded = json.loads(RECORDING.read_text())
    assert [s["step"] for s in recording_run] == [s["step"] for s in recorded]
    for got, want in zip(recording_run, recorded, strict=True):
        assert got == want, f"step {want['step']!r} answers differently"
