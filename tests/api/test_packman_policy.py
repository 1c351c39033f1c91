"""Policy "packman" through the API, with a tiny ONNX model built here (independent of models/)."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import onnx
from fastapi.testclient import TestClient

from tests.api.helpers import AUTH_A, assert_problem, new_shipment
from tests.checker import GivenBox, replay


def _write_model(models: Path, model_id: str) -> None:
    from onnx import TensorProto, helper

    from service.policies import features

    # q = sum of the features of each candidate: a real, deterministic Q-network stand-in
    graph = helper.make_graph(
        [helper.make_node("ReduceSum", [features.INPUT_NAME, "axes"], [features.OUTPUT_NAME], keepdims=0)],
        "sum-q",
        [helper.make_tensor_value_info(features.INPUT_NAME, TensorProto.FLOAT, ["K", features.N_FEATURES])],
        [helper.make_tensor_value_info(features.OUTPUT_NAME, TensorProto.FLOAT, ["K"])],
        [helper.make_tensor("axes", TensorProto.INT64, [1], [1])],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    onnx.checker.check_model(model)
    folder = models / model_id
    folder.mkdir(parents=True)
    data = model.SerializeToString()
    (folder / "model.onnx").write_bytes(data)
    manifest = {"name": "packman", "version": model_id.split("-")[-1], "created": "2026-01-01T00:00:00+00:00",
                "file": "model.onnx", "sha256": hashlib.sha256(data).hexdigest(), "reduction": "max", "k": 4}
    (folder / "manifest.json").write_text(json.dumps(manifest))


def test_packman_shipment_places_and_replays(client_for: Any, db_url: str, tmp_path: Path) -> None:
    models = tmp_path / "models"
    _write_model(models, "packman-t1")
    _write_model(models, "packman-t2")
    (models / "registry.json").write_text(json.dumps({"default": "packman-t1", "models": ["packman-t1", "packman-t2"]}))
    c: TestClient = client_for(db_url, models_dir=models)
    assert c.get("/readyz").json()["checks"]["models"] is True
    policies = c.get("/v1/policies", headers=AUTH_A).json()
    assert {m["id"] for m in policies["models"]} == {"packman-t1", "packman-t2"}
    assert next(p for p in policies["policies"] if p["name"] == "packman")["available"] is True
    # model null -> the registry default, pinned on the shipment
    ship = new_shipment(c, policy="packman", max_containers=2)
    assert ship["model"] == "packman-t1"
    assert new_shipment(c, policy="packman", model="packman-t2")["model"] == "packman-t2"
    assert_problem(c.post("/v1/shipments", json={"container": ship["container"], "policy": "packman",
                                                  "model": "packman-nope"}, headers=AUTH_A), 422, "model-unavailable")
    sizes = [(20, 15, 10), (30, 20, 15), (10, 10, 10)]
    boxes = []
    for n in range(30):
        size = sizes[n % 3]
        r = c.post(f"/v1/shipments/{ship['id']}/placements",
                   json={"box_id": f"p{n}", "size": dict(zip(("length", "width", "height"), size, strict=True))},
                   headers=AUTH_A)
        assert r.status_code == 201, r.text
        boxes.append(GivenBox(*size))
    body = c.get(f"/v1/shipments/{ship['id']}", headers=AUTH_A).json()
    placements = [(p["container"], p["position"]["x"], p["position"]["y"], p["position"]["z"],
                   p["extent"]["x"], p["extent"]["y"], p["extent"]["z"]) for p in body["placements"]]
    replay((80, 45, 45), placements, support="corners", max_containers=2, boxes=boxes)
