"""training/calibrate.py: the fixed-up threshold of an exported model, swept on validation episodes,
written as a new model version beside the untouched source."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from service.policies import FeatureScore
from service.policies.models import DEFAULT_MODELS_DIR, ModelRegistry
from service.policies.packman import PackMan
from training.calibrate import calibrate, fixed_up_kinds
from training.evaluate import run_episode
from training.mix import mix_episode, validation_mix
from training.seeds import VAL_SEED

SOURCE = "packman-mix-v1"


@pytest.fixture
def models(tmp_path: Path) -> Path:
    out = tmp_path / "models"
    shutil.copytree(DEFAULT_MODELS_DIR / SOURCE, out / SOURCE)
    (out / "registry.json").write_text(json.dumps({"default": SOURCE, "models": [SOURCE]}))
    return out


def test_the_kinds_with_this_side_up_boxes() -> None:
    assert fixed_up_kinds() == ["parcels", "rs_upright"]


def test_calibrate_writes_a_new_version_with_the_swept_threshold(models: Path) -> None:
    folder = calibrate(SOURCE, "pm", "v9", models, episodes=2, thresholds=(0.0, 1e9))
    manifest = json.loads((folder / "manifest.json").read_text())
    source = json.loads((models / SOURCE / "manifest.json").read_text())
    assert "min_advantage_fixed_up" not in source  # the source is untouched
    assert (manifest["name"], manifest["version"], manifest["sha256"]) == ("pm", "v9", source["sha256"])
    assert manifest["min_advantage"] == source["min_advantage"]
    record = manifest["calibration"]
    assert record["from"] == SOURCE and record["seeds"] == [VAL_SEED, VAL_SEED + 1]
    rows = {r["min_advantage_fixed_up"]: r for r in record["sweep"]}
    assert set(rows) == {0.0, 1e9}
    best = max(rows.values(), key=lambda r: (r["fill"], -r["min_advantage_fixed_up"]))
    assert manifest["min_advantage_fixed_up"] == best["min_advantage_fixed_up"]
    # every box of rs_upright keeps its side up, so at 1e9 the model never overrules feature_score there
    items = map(mix_episode, validation_mix(2, "rs_upright"))
    heuristic = [run_episode(FeatureScore(), episode, support)[0].fill for episode, support in items]
    assert rows[1e9]["fills"]["rs_upright"] == pytest.approx(float(np.mean(heuristic)))
    registry = ModelRegistry.load(models)
    assert registry.ready and registry.default == SOURCE  # registered, not made the default
    assert PackMan(registry, "pm-v9").min_advantage_fixed_up == manifest["min_advantage_fixed_up"]


def test_calibrate_refuses_to_overwrite(models: Path) -> None:
    with pytest.raises(ValueError, match="new id"):
        calibrate(SOURCE, "packman-mix", "v1", models, episodes=1)
    (models / "pm-v9").mkdir()
    with pytest.raises(FileExistsError):
        calibrate(SOURCE, "pm", "v9", models, episodes=1)
