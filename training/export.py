"""Export a trained PackMan Q-network to ONNX, write its manifest, register it, evaluate it.

    python -m training.export --checkpoint runs/pm-max/checkpoints/best.pt --name packman-max --version v1 \\
        --default --eval-episodes 50 --br-problems 100

Writes models/<name>-<version>/model.onnx and manifest.json, and adds the id to
models/registry.json (`--default` makes it the default). Layout: service/policies/models.py.

- ONNX: opset 17 (>= 17 asked), one input INPUT_NAME float32 [K, F] with K dynamic, one output
  OUTPUT_NAME float32 [K]; checked with onnx.checker (full_check). The legacy TorchScript
  exporter is used (dynamo=False): the torch.export-based one needs onnxscript, which this
  project does not install, and an MLP has nothing the legacy exporter gets wrong.
- Parity: `parity(net, path, rows)` is the largest |torch - ORT| over the rows; export refuses
  (raises) when it exceeds 1e-5 on random rows and on real states (the validation episode's
  first decisions).
- Manifest: name, version, created (UTC ISO), file, sha256, reduction, k, "features" (the feature
  set, service.policies.features.FEATURE_SETS) and "candidates" (the policy proposing the top-K),
  both from the training args ("v1" / "walle_seed" for a run that predates them), "min_advantage"
  (the checkpoint's validated threshold of features.pick, 0 without one), n_features, grid,
  extras, input/output names, opset, the training args (with seeds), the dataset, the code
  revision (below), the training summary and validation, and, with --eval-episodes, the
  evaluation against the candidate policy run through training.evaluate on the evaluation seeds (cut seed 0,
  episodes 0..n-1, never trained on) and, with --br-problems, on BR1 (thpack1, 587 x 233 x 220,
  one container) without retraining.
- Code revision (training.revision): `git rev-parse HEAD`, with "+dirty" only when MODEL_CODE_PATHS
  (the code that shapes a model: the engine, the policies with the shared state reduction, and
  training/) have uncommitted changes; other helpers' work elsewhere in the tree (service/api, service/store,
  tests, docs) does not make a model's revision dirty. "code_revision" is the revision the
  training ran from, which train_packman records in the run's summary.json at start; a run that
  predates that record falls back to the export-time revision. "export_code_revision" is the
  export-time revision (the exporter and the evaluation code), and "code_dirty_paths" /
  "export_dirty_paths" list the uncommitted model-code paths when a revision is dirty.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import onnx
import torch

from service.engine import ShipmentState
from service.policies import features
from service.policies.models import DEFAULT_MODELS_DIR, ModelRegistry, open_session, sha256_of
from service.policies.packman import PackMan, candidate_policy

from .datasets import episodes
from .evaluate import evaluate
from .qnet import QNetwork, make_qnet
from .revision import code_revision, dirty_model_paths
from .seeds import EVAL_SEED, seed_ranges, validation_episodes

OPSET = 17
PARITY_TOL = 1e-5


def load_checkpoint(path: Path) -> tuple[QNetwork, dict[str, Any]]:
    ckpt = torch.load(path, map_location="cpu", weights_only=False)
    args = ckpt["args"]
    net = make_qnet(args.get("net", "mlp"), int(ckpt["n_features"]), tuple(args["hidden"]))
    net.load_state_dict(ckpt["net"])
    net.eval()
    return net, ckpt


def export_onnx(net: QNetwork, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    net = net.eval()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        torch.onnx.export(
            net,
            (torch.zeros(features.DEFAULT_K, net.n_features),),
            str(path),
            input_names=[features.INPUT_NAME],
            output_names=[features.OUTPUT_NAME],
            dynamic_axes={features.INPUT_NAME: {0: "K"}, features.OUTPUT_NAME: {0: "K"}},
            opset_version=OPSET,
            dynamo=False,
        )
    onnx.checker.check_model(onnx.load(str(path)), full_check=True)


def parity(net: QNetwork, path: Path, rows: np.ndarray) -> float:
    """max |Q_torch - Q_ort| over the float32 (n, F) rows."""
    with torch.no_grad():
        expected = net(torch.from_numpy(rows)).numpy()
    got = open_session(path).run([features.OUTPUT_NAME], {features.INPUT_NAME: rows})[0]
    return float(np.max(np.abs(expected - got)))


def real_rows(
    reduction: str, k: int, decisions: int = 60, feature_set: str = "v1", candidates: str = "walle_seed"
) -> np.ndarray:
    """Feature rows of real states: the candidate policy's decisions of the first validation cut episode."""
    ep = validation_episodes("cut", 1)[0]
    state = ShipmentState(ep.container, ep.max_containers)
    ranker = candidate_policy(candidates)
    fset = features.check_feature_set(feature_set)
    out = []
    for box in ep.boxes[:decisions]:
        cands = ranker.rank(state, box, k)
        if not cands:
            continue
        out.append(features.candidate_features(state, box, cands, features.check_reduction(reduction), k, fset))
        state.place(cands[0], box)
    return np.concatenate(out)


def model_contract(args: dict[str, Any]) -> tuple[str, str]:
    """(feature set, candidate policy) of a run's args; a run before those args had v1 / walle_seed."""
    return str(args.get("features", "v1")), str(args.get("candidates", "walle_seed"))


def revisions(summary: dict[str, Any]) -> dict[str, Any]:
    """The manifest's code fields: the training run's revision (recorded in its summary) or, for a run
    that predates that record, the export-time one; the export-time revision; uncommitted paths of each."""
    export_revision = code_revision()
    export_dirty = dirty_model_paths() if export_revision.endswith("+dirty") else []
    out: dict[str, Any] = {}
    if summary.get("code_revision"):
        out["code_revision"] = summary["code_revision"]
        if summary.get("code_dirty_paths"):
            out["code_dirty_paths"] = summary["code_dirty_paths"]
    else:
        out["code_revision"] = export_revision
        if export_dirty:
            out["code_dirty_paths"] = export_dirty
    out["export_code_revision"] = export_revision
    if export_dirty:
        out["export_dirty_paths"] = export_dirty
    return out


def register(models_dir: Path, model_id: str, make_default: bool) -> None:
    path = models_dir / "registry.json"
    registry: dict[str, Any] = json.loads(path.read_text()) if path.exists() else {"default": None, "models": []}
    if model_id not in registry["models"]:
        registry["models"].append(model_id)
    if make_default or not registry.get("default"):
        registry["default"] = model_id
    path.write_text(json.dumps(registry, indent=1) + "\n")


def evaluation(models_dir: Path, model_id: str, eval_episodes: int, br_problems: int) -> dict[str, Any]:
    """The candidate policy vs this model through training.evaluate on the evaluation seeds (and BR1
    when asked)."""
    registry = ModelRegistry.load(models_dir)
    model_id = registry.resolve(model_id)
    _, candidates = features.manifest_contract(registry.manifest(model_id))
    factories = {candidates: lambda: candidate_policy(candidates), "packman": lambda: PackMan(registry, model_id)}
    out: dict[str, Any] = {}
    if eval_episodes:
        res = evaluate(factories, episodes("cut", eval_episodes, EVAL_SEED))
        out["cut"] = {
            "seed": EVAL_SEED,
            "episodes": eval_episodes,
            "summary": {s["policy"]: s for s in res.summaries()},
        }
    if br_problems:
        res = evaluate(factories, episodes("thpack1", br_problems, EVAL_SEED))
        out["br1"] = {
            "seed": EVAL_SEED,
            "problems": br_problems,
            "container": [587, 233, 220],
            "summary": {s["policy"]: s for s in res.summaries()},
        }
    return out


def export(
    checkpoint: Path,
    name: str,
    version: str,
    models_dir: Path = DEFAULT_MODELS_DIR,
    make_default: bool = False,
    eval_episodes: int = 0,
    br_problems: int = 0,
    run_dir: Path | None = None,
) -> Path:
    net, ckpt = load_checkpoint(checkpoint)
    args = ckpt["args"]
    model_id = f"{name}-{version}"
    folder = models_dir / model_id
    model_path = folder / "model.onnx"
    export_onnx(net, model_path)
    feature_set, candidates = model_contract(args)
    if features.n_features(feature_set) != net.n_features:
        raise RuntimeError(f"the network takes {net.n_features} features, feature set {feature_set} has "
                           f"{features.n_features(feature_set)}")
    rng = np.random.default_rng(0)
    random_rows = rng.uniform(-1, 1, size=(64, net.n_features)).astype(np.float32)
    errors = {
        "random": parity(net, model_path, random_rows),
        "real": parity(net, model_path, real_rows(args["reduction"], args["k"], 60, feature_set, candidates)),
    }
    if max(errors.values()) > PARITY_TOL:
        raise RuntimeError(f"torch vs ONNX Runtime differ by {errors} (> {PARITY_TOL})")
    run_dir = run_dir or checkpoint.parent.parent
    summary_path = run_dir / "summary.json"
    manifest: dict[str, Any] = {
        "name": name,
        "version": version,
        "created": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        "file": "model.onnx",
        "sha256": sha256_of(model_path),
        "reduction": args["reduction"],
        "k": args["k"],
        "features": feature_set,
        "candidates": candidates,
        "min_advantage": float(ckpt.get("min_advantage", 0.0)),
        **({} if ckpt.get("min_advantage_fixed_up") is None
           else {"min_advantage_fixed_up": float(ckpt["min_advantage_fixed_up"])}),
        "n_features": net.n_features,
        "grid": list(features.GRID),
        "extras": list(features.extra_names(feature_set)),
        "inputs": {features.INPUT_NAME: ["K", net.n_features]},
        "outputs": {features.OUTPUT_NAME: ["K"]},
        "opset": OPSET,
        "net": net.kind,
        "hidden": list(net.hidden),
        "parity_max_abs": errors,
        "training": {
            "args": args,
            "dataset": args["dataset"],
            "seeds": seed_ranges(args),
            "checkpoint_episode": ckpt.get("episode"),
            "validation": ckpt.get("validation"),
            "min_advantage_sweep": ckpt.get("min_advantage_sweep"),
            "min_advantage_fixed_up_sweep": ckpt.get("min_advantage_fixed_up_sweep"),
            "summary": json.loads(summary_path.read_text()) if summary_path.exists() else None,
        },
    }
    manifest.update(revisions(manifest["training"]["summary"] or {}))
    (folder / "manifest.json").write_text(json.dumps(manifest, indent=1) + "\n")
    register(models_dir, model_id, make_default)
    if eval_episodes or br_problems:
        manifest["evaluation"] = evaluation(models_dir, model_id, eval_episodes, br_problems)
        (folder / "manifest.json").write_text(json.dumps(manifest, indent=1) + "\n")
    return folder


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m training.export", description=__doc__.split("\n\n")[0])
    parser.add_argument("--checkpoint", type=Path, required=True)
    parser.add_argument("--name", default="packman")
    parser.add_argument("--version", required=True)
    parser.add_argument("--models-dir", type=Path, default=DEFAULT_MODELS_DIR)
    parser.add_argument("--default", action="store_true", help="make it the registry's default model")
    parser.add_argument(
        "--eval-episodes", type=int, default=0, help="cut evaluation episodes (seed 0) for the manifest"
    )
    parser.add_argument("--br-problems", type=int, default=0, help="BR1 (thpack1) problems for the manifest")
    ns = parser.parse_args(argv)
    folder = export(ns.checkpoint, ns.name, ns.version, ns.models_dir, ns.default, ns.eval_episodes, ns.br_problems)
    manifest = json.loads((folder / "manifest.json").read_text())
    print(json.dumps({k: manifest[k] for k in ("name", "version", "sha256", "parity_max_abs")}, indent=1))
    for key, ev in manifest.get("evaluation", {}).items():
        for policy, s in ev["summary"].items():
            print(
                key,
                policy,
                "containers",
                s["containers_used_mean"],
                "ratio",
                s["competitive_ratio_mean"],
                "fill",
                s["fill_mean"],
                "p50 ms",
                s["decision_ms_p50"],
            )
    print(f"wrote {folder}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
