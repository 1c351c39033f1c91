"""ModelRegistry refusals that the checksum test (tests/training/test_packman_export.py) does not cover."""

from __future__ import annotations

import json
from pathlib import Path

import onnx
import pytest

from service.policies import features
from service.policies.models import ModelRegistry, ModelUnavailable, sha256_of


def _write(models: Path, model_id: str, n_features: int) -> None:
    from onnx import TensorProto, helper

    axes = helper.make_tensor("axes", TensorProto.INT64, [1], [1])
    graph = helper.make_graph(
        [helper.make_node("ReduceSum", [features.INPUT_NAME, "axes"], [features.OUTPUT_NAME], keepdims=0)],
        "q",
        [helper.make_tensor_value_info(features.INPUT_NAME, TensorProto.FLOAT, ["K", n_features])],
        [helper.make_tensor_value_info(features.OUTPUT_NAME, TensorProto.FLOAT, ["K"])],
        initializer=[axes],
    )
    folder = models / model_id
    folder.mkdir(parents=True)
    onnx.save(helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)]), str(folder / "model.onnx"))
    manifest = {"name": "packman", "version": "t", "created": "2026-01-01T00:00:00+00:00", "file": "model.onnx"}
    manifest["sha256"] = sha256_of(folder / "model.onnx")
    (folder / "manifest.json").write_text(json.dumps(manifest))


def test_model_with_other_inputs_is_refused_at_load_and_others_still_serve(tmp_path: Path) -> None:
    models = tmp_path / "models"
    _write(models, "packman-good", features.N_FEATURES)
    _write(models, "packman-wide", features.N_FEATURES + 1)
    (models / "registry.json").write_text(
        json.dumps({"default": "packman-good", "models": ["packman-good", "packman-wide"]})
    )
    registry = ModelRegistry.load(models)
    status = {s.id: s for s in registry.statuses()}
    assert status["packman-good"].ok
    assert not status["packman-wide"].ok and "inputs do not match" in (status["packman-wide"].error or "")
    assert not registry.ready
    assert registry.resolve(None) == "packman-good"
    with pytest.raises(ModelUnavailable, match="refused"):
        registry.resolve("packman-wide")


def test_missing_or_unreadable_registry_leaves_packman_unavailable(tmp_path: Path) -> None:
    assert ModelRegistry.load(tmp_path).statuses() == []
    with pytest.raises(ModelUnavailable, match="no PackMan model"):
        ModelRegistry.load(tmp_path).resolve(None)
    (tmp_path / "registry.json").write_text("{not json")
    registry = ModelRegistry.load(tmp_path)
    assert registry.default is None and registry.statuses() == []
