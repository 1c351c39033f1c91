"""The code revision a model comes from: `git rev-parse HEAD`, "+dirty" when the model code has
uncommitted changes. Training records it at the start of a run, export at export time."""

from __future__ import annotations

import subprocess
from pathlib import Path

MODEL_CODE_PATHS = ("service/engine", "service/policies", "training")
"""Repository paths whose code shapes a trained model (training imports nothing else of ours)."""


def dirty_model_paths(root: Path | None = None) -> list[str]:
    """`git status --porcelain` lines (changed or untracked files) under MODEL_CODE_PATHS."""
    root = root or Path(__file__).resolve().parents[1]
    out = subprocess.run(
        ["git", "status", "--porcelain", "--", *MODEL_CODE_PATHS], cwd=root, capture_output=True, text=True, check=True
    ).stdout
    # pycache and other ignored files never show; the line is "XY path"
    return [line[3:] for line in out.splitlines() if line.strip()]


def code_revision(root: Path | None = None) -> str:
    """HEAD's commit, + "+dirty" when MODEL_CODE_PATHS hold uncommitted changes; "unknown" without git."""
    root = root or Path(__file__).resolve().parents[1]
    try:
        head = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, check=True
        ).stdout.strip()
        dirty = dirty_model_paths(root)
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head + ("+dirty" if dirty else "")
