"""/livez, /readyz, /metrics, /docs, /openapi.json, /v1/policies."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

from fastapi.testclient import TestClient

from service.policies import DEFAULT_POLICY
from tests.api.helpers import AUTH_A, assert_problem, new_shipment


def test_livez_and_readyz(client: TestClient) -> None:
    assert client.get("/livez").status_code == 200
    r = client.get("/readyz")
    assert r.status_code == 200
    body = r.json()
    assert body["status"] == "ok"
    assert body["checks"] == {"store": True, "kernels": True, "models": True}


def test_readyz_is_503_problem_when_the_store_is_unreachable(client_for: Any, tmp_path: Path) -> None:
    # nothing listens on port 1: the store cannot connect; the process still starts and says why
    from service.app import create_app
    from service.settings import Settings

    app = create_app(Settings(database_url="postgresql://postgres@127.0.0.1:1/test?connect_timeout=1",
                              models_dir=tmp_path / "none", api_keys="key-a:tenant-a"))
    with TestClient(app, raise_server_exceptions=False) as app_client:
        assert app_client.get("/livez").status_code == 200
        body = assert_problem(app_client.get("/readyz"), 503, "not-ready")
        assert body["checks"]["store"] is False
        assert "store" in body["reasons"] and "store" in body["detail"]
        r = app_client.post("/v1/shipments", json={"container": {"length": 5, "width": 5, "height": 5}},
                            headers=AUTH_A)
        assert_problem(r, 503, "store-unavailable")
        assert r.headers["retry-after"] == "1"


def test_readyz_reports_a_refused_model(client_for: Any, db_url: str, tmp_path: Path) -> None:
    models = tmp_path / "models"
    (models / "packman-v9").mkdir(parents=True)
    (models / "registry.json").write_text(json.dumps({"default": "packman-v9", "models": ["packman-v9"]}))
    (models / "packman-v9" / "manifest.json").write_text(json.dumps({"name": "packman", "version": "v9",
                                                                     "file": "model.onnx", "sha256": "00"}))
    from service.app import create_app
    from service.settings import Settings

    app = create_app(Settings(database_url=db_url, models_dir=models, api_keys="key-a:tenant-a"))
    with TestClient(app, raise_server_exceptions=False) as c:
        body = assert_problem(c.get("/readyz"), 503, "not-ready")
        assert body["checks"]["models"] is False
        assert "packman-v9" in body["reasons"]["models"]
        assert body["models"][0]["id"] == "packman-v9" and body["models"][0]["ok"] is False
        policies = c.get("/v1/policies", headers=AUTH_A).json()
        assert policies["default_model"] == "packman-v9"
        packman = next(p for p in policies["policies"] if p["name"] == "packman")
        assert packman["available"] is False and "refused" in packman["detail"]
        r = c.post("/v1/shipments", json={"container": {"length": 9, "width": 9, "height": 9}, "policy": "packman"},
                   headers=AUTH_A)
        assert_problem(r, 422, "model-unavailable")


def test_policies_lists_every_policy(client: TestClient) -> None:
    body = client.get("/v1/policies", headers=AUTH_A).json()
    names = {p["name"]: p for p in body["policies"]}
    heuristics = {"feature_score", "forecast", "walle", "walle_seed", "dbl", "hm", "first_fit", "floor_building",
                  "column_building"}
    assert set(names) == heuristics | {"packman"}
    assert all(names[n]["available"] for n in heuristics)
    assert names["packman"]["available"] is False
    assert "no PackMan model is registered" in names["packman"]["detail"]
    assert body["models"] == [] and body["default_model"] is None


def _sample(text: str, name: str, **labels: str) -> float:
    total = 0.0
    for line in text.splitlines():
        if not line.startswith(name + "{") and not line.startswith(name + " "):
            continue
        if all(f'{k}="{v}"' in line for k, v in labels.items()):
            total += float(line.rsplit(" ", 1)[1])
    return total


def test_metrics_count_requests_placements_and_rejections(client: TestClient) -> None:
    sid = new_shipment(client, container={"length": 10, "width": 10, "height": 10}, max_containers=1)["id"]
    box = {"size": {"length": 10, "width": 10, "height": 6}}
    url = f"/v1/shipments/{sid}/placements"
    assert client.post(url, json={"box_id": "a", **box}, headers=AUTH_A).status_code == 201
    assert client.post(url, json={"box_id": "b", **box}, headers=AUTH_A).status_code == 422
    r = client.get("/metrics")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/plain")
    text = r.text
    assert _sample(text, "packing_placements_total", policy=DEFAULT_POLICY) == 1
    assert _sample(text, "packing_rejections_total", policy=DEFAULT_POLICY, reason="no-feasible-position") == 1
    route = "/v1/shipments/{shipment_id}/placements"
    assert _sample(text, "packing_http_request_duration_seconds_count", route=route, status="201") == 1
    assert _sample(text, "packing_http_request_duration_seconds_count", route=route, status="422") == 1
    assert 'le="0.002"' in text
    # ids never become label values
    assert sid not in text
    assert re.search(r"packing_live_shipments \d", text)
    # one writer: no race lost, nothing decided under the store's lock
    assert re.search(r"^packing_lost_races_total 0\.0$", text, re.MULTILINE)
    assert re.search(r"^packing_serialised_decisions_total 0\.0$", text, re.MULTILINE)


def test_docs_and_openapi(client: TestClient) -> None:
    docs = client.get("/docs")
    assert docs.status_code == 200 and "swagger" in docs.text.lower()
    schema = client.get("/openapi.json").json()
    paths = schema["paths"]
    assert set(paths) >= {"/v1/shipments", "/v1/shipments/{shipment_id}", "/v1/shipments/{shipment_id}/close",
                          "/v1/shipments/{shipment_id}/placements", "/v1/policies", "/livez", "/readyz", "/metrics"}
    create = paths["/v1/shipments"]["post"]
    assert "application/problem+json" in create["responses"]["422"]["content"]
    assert "HTTPValidationError" not in json.dumps(schema)
    assert schema["components"]["securitySchemes"]["HTTPBearer"]["scheme"] == "bearer"
