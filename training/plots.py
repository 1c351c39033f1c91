"""The charts of training/, written as PNG files (matplotlib, non-interactive Agg backend)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np


def pyplot() -> Any:
    """matplotlib.pyplot on the Agg backend (files only, no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def learning_curve(
    rows: Sequence[Mapping[str, Any]], val_rows: Sequence[Mapping[str, Any]], path: Path, title: str
) -> None:
    """A PackMan training run: each episode's fill and its rolling mean against WallE's on the same
    episodes, tau, and the greedy validation runs against WallE on the validation episodes."""
    plt = pyplot()
    ep = np.array([r["episode"] for r in rows])
    fill = np.array([r["fill"] for r in rows])
    walle = np.array([r["walle_fill"] for r in rows])
    tau = np.array([r["tau"] for r in rows])
    window = max(1, min(25, len(rows) // 5))
    kernel = np.ones(window) / window
    fig, ax = plt.subplots(figsize=(9, 4.5))
    ax.plot(ep, 100 * fill, ".", color="tab:blue", alpha=0.25, markersize=3, label="PackMan episode fill")
    if len(rows) >= window:
        xs = ep[window - 1 :]
        ax.plot(xs, 100 * np.convolve(fill, kernel, "valid"), color="tab:blue", label=f"PackMan (rolling {window})")
        ax.plot(
            xs,
            100 * np.convolve(walle, kernel, "valid"),
            color="tab:orange",
            label=f"WallE same episodes (rolling {window})",
        )
    ax.plot(ep, 100 * tau, color="black", linestyle="--", linewidth=1, label="tau (running mean fill)")
    if val_rows:
        ax.plot(
            [v["episode"] for v in val_rows],
            [100 * v["fill"] for v in val_rows],
            "o-",
            color="tab:green",
            label="greedy validation fill",
        )
        ax.plot(
            [v["episode"] for v in val_rows],
            [100 * v["walle_fill"] for v in val_rows],
            "s:",
            color="tab:red",
            label="WallE validation fill",
        )
    ax.set_xlabel("training episode")
    ax.set_ylabel("fill %")
    ax.set_title(title)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
