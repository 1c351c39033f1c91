"""ONNX export of the Q-network: checker, dynamic K, torch/ORT parity on random and real states,
manifest and registry, and the registry's refusal of a model whose bytes no longer match."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import onnx
import pytest
import torch

from service.policies import features
from service.policies.models import DEFAULT_MODELS_DIR, ModelRegistry, ModelUnavailable, open_session, sha256_of
from service.policies.packman import PackMan
from training.export import OPSET, PARITY_TOL, export, export_onnx, parity, real_rows
from training.qnet import QNet, make_qnet


@pytest.fixture(scope="module")
def net() -> QNet:
    torch.manual_seed(1)
    return QNet().eval()


def assert_serves_at_parity(net: torch.nn.Module, policy: PackMan, decisions: int, feature_set: str = "v2") -> None:
    """Serving's Q (ONNX Runtime) against torch's on the same rows of a live cut state, the model choosing."""
    from service.engine import ShipmentState
    from service.policies import FeatureScore
    from training.datasets import cut_episodes

    ep = next(cut_episodes(1, seed=9))
    state = ShipmentState(ep.container, ep.max_containers)
    for box in ep.boxes[:decisions]:
        cands = FeatureScore().rank(state, box, 10)
        rows = features.candidate_features(state, box, cands, "max", 10, feature_set)  # type: ignore[arg-type]
        with torch.no_grad():
            expected = net(torch.from_numpy(rows)).numpy()
        np.testing.assert_allclose(policy.q_values(rows), expected, atol=PARITY_TOL)
        state.place(policy.choose(state, box))  # type: ignore[arg-type]


def test_onnx_is_valid_with_dynamic_k_and_named_io(tmp_path: Path, net: QNet) -> None:
    path = tmp_path / "q.onnx"
    export_onnx(net, path)
    model = onnx.load(str(path))
    onnx.checker.check_model(model, full_check=True)
    assert model.opset_import[0].version >= OPSET >= 17
    session = open_session(path)
    features.check_session_inputs(session)
    assert [o.name for o in session.get_outputs()] == [features.OUTPUT_NAME]
    for k in (1, 3, 10, 17):
        rows = np.random.default_rng(k).random((k, features.N_FEATURES), dtype=np.float32)
        assert session.run([features.OUTPUT_NAME], {features.INPUT_NAME: rows})[0].shape == (k,)


@pytest.mark.parametrize("reduction", features.REDUCTIONS)
def test_torch_and_onnxruntime_agree_on_random_and_real_states(tmp_path: Path, net: QNet, reduction: str) -> None:
    path = tmp_path / "q.onnx"
    export_onnx(net, path)
    rng = np.random.default_rng(0)
    random_rows = rng.uniform(-1, 1, size=(200, features.N_FEATURES)).astype(np.float32)
    real = real_rows(reduction, 10)
    assert real.shape[0] > 100 and np.ptp(real[:, : features.VIEW_SIZE]) > 0
    assert parity(net, path, random_rows) <= PARITY_TOL
    assert parity(net, path, real) <= PARITY_TOL


def test_export_writes_manifest_and_registry(tmp_path: Path, net: QNet) -> None:
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    args = {"hidden": [256, 64], "reduction": "aggregate", "k": 10, "dataset": "cut", "base_seed": 1000, "episodes": 3}
    torch.save(
        {"net": net.state_dict(), "args": args, "n_features": features.N_FEATURES, "episode": 2},
        run / "checkpoints" / "best.pt",
    )
    models = tmp_path / "models"
    folder = export(run / "checkpoints" / "best.pt", "packman-test", "v9", models, make_default=True)
    manifest = json.loads((folder / "manifest.json").read_text())
    assert manifest["sha256"] == sha256_of(folder / "model.onnx")
    assert manifest["reduction"] == "aggregate" and manifest["k"] == 10 and manifest["opset"] >= 17
    assert manifest["training"]["args"] == args and manifest["code_revision"]
    assert json.loads((models / "registry.json").read_text()) == {
        "default": "packman-test-v9",
        "models": ["packman-test-v9"],
    }
    registry = ModelRegistry.load(models)
    assert registry.ready and registry.resolve(None) == "packman-test-v9"
    assert PackMan(registry, "packman-test-v9").reduction == "aggregate"


def test_corrupted_committed_model_is_refused(tmp_path: Path) -> None:
    registry_file = json.loads((DEFAULT_MODELS_DIR / "registry.json").read_text())
    model_id = registry_file["default"]
    models = tmp_path / "models"
    shutil.copytree(DEFAULT_MODELS_DIR / model_id, models / model_id)
    (models / "registry.json").write_text(json.dumps({"default": model_id, "models": [model_id]}))
    assert ModelRegistry.load(models).ready  # the copy itself is fine
    path = models / model_id / "model.onnx"
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    registry = ModelRegistry.load(models)
    assert not registry.ready
    (status,) = registry.statuses()
    assert not status.ok and "sha256 mismatch" in (status.error or "")
    assert status.public()["error"] == status.error
    with pytest.raises(ModelUnavailable, match="refused"):
        registry.resolve(model_id)


def _git(root: Path, *args: str) -> None:
    import subprocess

    subprocess.run(
        ["git", "-c", "user.name=t", "-c", "user.email=t@t", *args], cwd=root, check=True, capture_output=True
    )


def test_code_revision_is_dirty_only_for_model_code(tmp_path: Path) -> None:
    from training.revision import MODEL_CODE_PATHS, code_revision, dirty_model_paths

    assert "training" in MODEL_CODE_PATHS and "service/engine" in MODEL_CODE_PATHS
    (tmp_path / "training").mkdir()
    (tmp_path / "service" / "store").mkdir(parents=True)
    (tmp_path / "training" / "env.py").write_text("a = 1\n")
    (tmp_path / "service" / "store" / "db.py").write_text("b = 1\n")
    _git(tmp_path, "init", "-q")
    _git(tmp_path, "add", ".")
    _git(tmp_path, "commit", "-q", "-m", "one")
    clean = code_revision(tmp_path)
    assert len(clean) == 40 and not clean.endswith("+dirty")
    # another helper's uncommitted store change and a new README do not touch the model code
    (tmp_path / "service" / "store" / "db.py").write_text("b = 2\n")
    (tmp_path / "README.md").write_text("hi\n")
    assert code_revision(tmp_path) == clean and dirty_model_paths(tmp_path) == []
    (tmp_path / "training" / "env.py").write_text("a = 2\n")
    (tmp_path / "training" / "new.py").write_text("c = 1\n")
    assert code_revision(tmp_path) == clean + "+dirty"
    assert sorted(dirty_model_paths(tmp_path)) == ["training/env.py", "training/new.py"]


def test_manifest_names_the_training_revision_from_the_run_summary() -> None:
    from training.export import revisions
    from training.revision import code_revision

    recorded = {"code_revision": "0" * 40 + "+dirty", "code_dirty_paths": ["training/env.py"]}
    got = revisions(recorded)
    assert got["code_revision"] == recorded["code_revision"]
    assert got["code_dirty_paths"] == ["training/env.py"]
    assert got["export_code_revision"] == code_revision()
    # a run from before summaries recorded it: the export-time revision stands in
    assert revisions({})["code_revision"] == code_revision()


@pytest.mark.parametrize("feature_set", ["v2", "v3"])
def test_export_records_its_contract_and_serves_at_parity(tmp_path: Path, feature_set: str) -> None:
    torch.manual_seed(2)
    width = features.n_features(feature_set)
    net = QNet(width, (32,)).eval()
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    args = {"hidden": [32], "reduction": "max", "k": 10, "dataset": "mix", "base_seed": 1000, "episodes": 3,
            "features": feature_set, "candidates": "feature_score"}
    torch.save({"net": net.state_dict(), "args": args, "n_features": net.n_features, "episode": 2},
               run / "checkpoints" / "best.pt")
    folder = export(run / "checkpoints" / "best.pt", "packman-test", "v1", tmp_path / "models")
    manifest = json.loads((folder / "manifest.json").read_text())
    assert (manifest["features"], manifest["candidates"], manifest["n_features"]) == (
        feature_set, "feature_score", {"v2": 1628, "v3": 1660}[feature_set])
    history = [*features.HISTORY_EXTRAS] if feature_set == "v3" else []
    assert manifest["extras"] == [*features.EXTRAS, *features.SCORE_EXTRAS, *history]
    assert max(manifest["parity_max_abs"].values()) <= PARITY_TOL
    rows = real_rows("max", 10, 40, feature_set, "feature_score")
    assert rows.shape[1] == width and parity(net, folder / "model.onnx", rows) <= PARITY_TOL
    registry = ModelRegistry.load(tmp_path / "models")
    policy = PackMan(registry, "packman-test-v1")
    assert (policy.feature_set, policy.candidates) == (feature_set, "feature_score")
    assert_serves_at_parity(net, policy, 30, feature_set)
    with pytest.raises(RuntimeError, match="feature set"):
        bad = dict(args, features="v1")
        torch.save({"net": net.state_dict(), "args": bad, "n_features": net.n_features}, run / "checkpoints" / "x.pt")
        export(run / "checkpoints" / "x.pt", "packman-bad", "v1", tmp_path / "models")


def test_cnn_export_records_its_net_and_serves_at_parity(tmp_path: Path) -> None:
    torch.manual_seed(3)
    net = make_qnet("cnn", features.n_features("v2"), (32, 16))
    with torch.no_grad():  # running statistics away from (0, 1), so that eval-mode normalisation is exercised
        net.norm.running_mean.uniform_(-0.5, 0.5)
        net.norm.running_var.uniform_(0.5, 2.0)
    net.eval()
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    args = {"hidden": [32, 16], "reduction": "max", "k": 10, "dataset": "mix", "base_seed": 1000, "episodes": 3,
            "features": "v2", "candidates": "feature_score", "net": "cnn"}
    torch.save({"net": net.state_dict(), "args": args, "n_features": net.n_features, "episode": 2},
               run / "checkpoints" / "best.pt")
    folder = export(run / "checkpoints" / "best.pt", "packman-cnntest", "v1", tmp_path / "models")
    manifest = json.loads((folder / "manifest.json").read_text())
    assert (manifest["net"], manifest["hidden"], manifest["n_features"]) == ("cnn", [32, 16], 1628)
    assert max(manifest["parity_max_abs"].values()) <= PARITY_TOL
    session = open_session(folder / "model.onnx")
    features.check_session_inputs(session, "v2")
    for k in (1, 4, 10):
        rows = np.random.default_rng(k).random((k, 1628), dtype=np.float32)
        assert session.run([features.OUTPUT_NAME], {features.INPUT_NAME: rows})[0].shape == (k,)
    assert_serves_at_parity(net, PackMan(ModelRegistry.load(tmp_path / "models"), "packman-cnntest-v1"), 20)
