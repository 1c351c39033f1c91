"""Calibrate an exported PackMan's gate for boxes that keep one side up, on validation episodes only.

    python -m training.calibrate --model packman-mix-v1 --name packman-mix --version v2 [--default]

A model's "min_advantage" (features.pick) is one threshold for every box. A network trained mostly on
boxes free to turn may judge a this-side-up box worse than its teacher, and one threshold cannot say
so. This plays the served policy (service.policies.packman.PackMan, the ONNX model as the API runs it)
on the validation items (training.mix.validation_mix, dataset seeds from seeds.VAL_SEED: never an
evaluation episode) of every mix kind whose boxes keep one side up, with the fixed-up threshold at
each of THRESHOLDS and the model's own threshold for the other boxes. The best by the mean over those
kinds of each kind's mean fill (ties to the smaller threshold) becomes "min_advantage_fixed_up".

Nothing is changed in place: the result is a new model version, the same model.onnx (same sha256)
with the manifest updated and a "calibration" record (source model, kinds, seeds, the whole sweep,
code revision), registered in models/registry.json (`--default` makes it the default).
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np

from service.policies import features
from service.policies.models import ModelRegistry
from service.policies.packman import PackMan

from .evaluate import run_episode
from .export import register
from .mix import KIND_NAMES, mix_episode, validation_mix
from .revision import code_revision

THRESHOLDS = (0.0, 0.1, 0.3, 0.6, 1.0, 2.0, 5.0)
"""Fixed-up thresholds tried; also the thresholds training sweeps (train_packman.Args.min_advantages)."""
DEFAULT_EPISODES = 60
"""Validation items per kind."""


def fixed_up_kinds() -> list[str]:
    """The mix kinds whose first validation episode holds a box that keeps one side up."""
    out = []
    for kind in KIND_NAMES:
        episode, _ = mix_episode(validation_mix(1, kind)[0])
        if any(features.keeps_up(b) for b in episode.boxes):
            out.append(kind)
    return out


def sweep(
    registry: ModelRegistry, model_id: str, kinds: list[str], episodes: int, thresholds: tuple[float, ...] = THRESHOLDS
) -> list[dict[str, Any]]:
    """One row per threshold: the mean fill per kind and their mean (the key)."""
    items = {kind: [mix_episode(item) for item in validation_mix(episodes, kind)] for kind in kinds}
    rows = []
    for threshold in thresholds:
        fills: dict[str, float] = {}
        policy = PackMan(registry, model_id)  # holds no episode state: one serves every episode
        policy.min_advantage_fixed_up = threshold
        for kind, pairs in items.items():
            fills[kind] = float(np.mean([run_episode(policy, episode, support)[0].fill for episode, support in pairs]))
        rows.append({"min_advantage_fixed_up": threshold, "fill": float(np.mean(list(fills.values()))), "fills": fills})
    return rows


def best_threshold(rows: list[dict[str, Any]]) -> float:
    """The highest mean fill, ties to the smaller threshold."""
    return float(min(rows, key=lambda r: (-r["fill"], r["min_advantage_fixed_up"]))["min_advantage_fixed_up"])


def calibrate(
    model: str | None,
    name: str,
    version: str,
    models_dir: Path | None = None,
    episodes: int = DEFAULT_EPISODES,
    make_default: bool = False,
    thresholds: tuple[float, ...] = THRESHOLDS,
) -> Path:
    """Sweep, then write and register models/<name>-<version> (see the module docstring)."""
    registry = ModelRegistry.load(models_dir)
    source = registry.resolve(model)
    models_dir = registry.models_dir
    model_id = f"{name}-{version}"
    if model_id == source:
        raise ValueError("the calibrated model needs a new id: the source model stays as it is")
    folder = models_dir / model_id
    if folder.exists():
        raise FileExistsError(f"{folder} exists")
    kinds = fixed_up_kinds()
    if not kinds:
        raise ValueError("no validation kind holds a box that keeps one side up")
    rows = sweep(registry, source, kinds, episodes, thresholds)
    chosen = best_threshold(rows)
    manifest = dict(registry.manifest(source))
    first = validation_mix(1)[0].seed
    manifest.update(
        {
            "name": name,
            "version": version,
            "created": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
            "min_advantage_fixed_up": chosen,
            "calibration": {
                "from": source,
                "kinds": kinds,
                "episodes_per_kind": episodes,
                "seeds": [first, first + episodes - 1],
                "key": "mean over the kinds of each kind's mean fill; ties to the smaller threshold",
                "sweep": rows,
                "code_revision": code_revision(),
            },
        }
    )
    shutil.copytree(models_dir / source, folder)
    (folder / "manifest.json").write_text(json.dumps(manifest, indent=1) + "\n")
    register(models_dir, model_id, make_default)
    return folder


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m training.calibrate", description=__doc__.split("\n\n")[0])
    parser.add_argument("--model", default=None, help="source model id (default: the registry's default)")
    parser.add_argument("--name", required=True, help="the new model's name")
    parser.add_argument("--version", required=True, help="the new model's version")
    parser.add_argument("--models-dir", type=Path, default=None)
    parser.add_argument("--episodes", type=int, default=DEFAULT_EPISODES, help="validation items per kind")
    parser.add_argument("--default", action="store_true", help="make it the registry's default model")
    ns = parser.parse_args(argv)
    if ns.episodes < 1:
        parser.error("--episodes must be >= 1")
    folder = calibrate(ns.model, ns.name, ns.version, ns.models_dir, ns.episodes, ns.default)
    manifest = json.loads((folder / "manifest.json").read_text())
    for row in manifest["calibration"]["sweep"]:
        per_kind = ", ".join(f"{k} {100 * v:.2f}" for k, v in row["fills"].items())
        print(f"min_advantage_fixed_up {row['min_advantage_fixed_up']:>4}: mean {100 * row['fill']:.2f} % ({per_kind})")
    print(f"chose {manifest['min_advantage_fixed_up']}; wrote {folder}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
