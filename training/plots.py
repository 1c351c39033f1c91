"""The charts of training/, written as PNG files (matplotlib, non-interactive Agg backend): the PackMan
learning curve, the evaluation of one dataset and of every suite."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .suites import Suite


def pyplot() -> Any:
    """matplotlib.pyplot on the Agg backend (files only, no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def learning_curve(
    rows: Sequence[Mapping[str, Any]], val_rows: Sequence[Mapping[str, Any]], path: Path, title: str
) -> None:
    """A PackMan training run: each episode's fill and its rolling mean against the candidate
    heuristic's on the same episodes, tau, and the greedy validation runs against the heuristic on the
    validation episodes."""
    plt = pyplot()
    ep = np.array([r["episode"] for r in rows])
    fill = np.array([r["fill"] for r in rows])
    walle = np.array([r["heuristic_fill"] for r in rows])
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
            label=f"heuristic, same episodes (rolling {window})",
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
            [100 * v["heuristic_fill"] for v in val_rows],
            "s:",
            color="tab:red",
            label="heuristic validation fill",
        )
    ax.set_xlabel("training episode")
    ax.set_ylabel("fill %")
    ax.set_title(title)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def policy_chart(
    summaries: Sequence[Mapping[str, Any]], episodes: Sequence[Any], path: Path, title: str
) -> None:
    """Three bar panels per policy: fill (mean +- std), containers used (boxes unplaced when the
    episodes have a single container), decision ms p50 / p99. summaries: PolicyResult.summary() rows;
    episodes: every EpisodeResult behind them (their max_containers and optimum)."""
    plt = pyplot()
    import matplotlib.ticker

    names = [s["policy"] for s in summaries]
    xs = np.arange(len(names))
    fig, axes = plt.subplots(1, 3, figsize=(4 + 1.6 * len(names) * 1.5, 4.2))
    fill_ax, count_ax, time_ax = axes
    fill_ax.bar(xs, [100 * (s["fill_mean"] or 0) for s in summaries],
                yerr=[100 * (s["fill_std"] or 0) for s in summaries], capsize=3, color="tab:blue")
    fill_ax.set_ylabel("fill % (mean ± std over episodes)")
    if any(e.max_containers > 1 for e in episodes):
        count_ax.bar(xs, [s["containers_used_mean"] or 0 for s in summaries], color="tab:orange")
        count_ax.set_ylabel("containers used (mean)")
        optima = {e.optimum for e in episodes if e.optimum is not None}
        if len(optima) == 1:
            count_ax.axhline(optima.pop(), color="black", linestyle="--", linewidth=1, label="optimum")
            count_ax.legend(loc="lower right")
    else:  # single container: the count is always 1, what fit is the story
        count_ax.bar(xs, [s["boxes_unplaced_mean"] or 0 for s in summaries], color="tab:orange")
        count_ax.set_ylabel("boxes unplaced (mean)")
    width = 0.4
    time_ax.bar(xs - width / 2, [s["decision_ms_p50"] or 0 for s in summaries], width, label="p50")
    time_ax.bar(xs + width / 2, [s["decision_ms_p99"] or 0 for s in summaries], width, label="p99")
    time_ax.set_yscale("log")
    time_ax.yaxis.set_major_locator(matplotlib.ticker.LogLocator(subs=(1.0, 2.0, 5.0)))
    time_ax.yaxis.set_major_formatter(matplotlib.ticker.FormatStrFormatter("%g"))  # 0.2, not 2 x 10^-1
    time_ax.yaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    time_ax.set_ylabel("decision time, ms")
    time_ax.legend()
    for ax in axes:
        ax.set_xticks(xs, names, rotation=30, ha="right")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def suite_chart(
    cells: Mapping[str, Mapping[str, dict[str, Any]]], suite_list: Sequence[Suite], path: Path
) -> None:
    """One bar panel per suite, a bar per policy (ratio and container totals: lower is better); cells
    as training.evaluate.run_suites returns them."""
    plt = pyplot()

    names = list(cells)
    cols = 4
    rows = (len(suite_list) + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 3 * rows), squeeze=False)
    xs = np.arange(len(names))
    colours = plt.get_cmap("tab10")(np.arange(len(names)) % 10)
    for ax, s in zip(axes.flat, suite_list, strict=False):
        values = [cells[n][s.name]["value"] or 0 for n in names]
        ax.bar(xs, values, color=colours)
        lower = s.metric != "fill"
        ax.set_title(s.title + (" (lower is better)" if lower else ""), fontsize=9)
        finite = [v for v in values if v]
        if finite:
            lo, hi = min(finite), max(finite)
            ax.set_ylim(max(0.0, lo - 0.15 * (hi - lo + 1e-9) - 0.02 * hi), hi + 0.1 * (hi - lo + 1e-9) + 0.01 * hi)
        ax.set_xticks(xs, names, rotation=40, ha="right", fontsize=7)
    for ax in list(axes.flat)[len(suite_list) :]:
        ax.axis("off")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
