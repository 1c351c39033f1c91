"""What the expert gives and what Q-learning adds: PackMan models next to the default heuristic on the
reported suites, per episode, with a sign test.

    python -m training.ablation --models-dir runs/ablation-models --models bc=packman-bc-v1,dqn=packman-v2-v1 \\
        --expert --suites cut,rs_corners,br1 --episodes 10 --jobs 2

Per suite (training.suites, evaluation seed 0) and row: the suite's headline figure (cut: containers
per optimal one; RS, BR, parcels: fill %; IMM: containers) over the first --episodes episodes, and
against feature_score (the default heuristic) on the same episodes the sign test: wins / losses /
ties per episode (cut and IMM: fewer containers, then higher fill; the others: higher fill) and the
exact two-sided binomial p over the non-tied episodes. "expert" is training.expert's offline search
(it knows each episode's future boxes: an upper reference for cloning, never a servable policy).

`--suites val` (or val:<kind>, a training.mix kind) runs the validation episodes of the training mix
instead (their seeds: training.mix.validation_mix, never evaluation ones): what the default model is
chosen on. cut kinds report containers per optimal one, the others fill %.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from service.engine import ShipmentState, warm_up
from service.policies import FeatureScore

from .datasets import Episode
from .evaluate import run_episode
from .expert import DEFAULT_EXPERT_K, DEFAULT_HORIZON, Expert, expert_episode
from .mix import KIND_NAMES, mix_episode, validation_mix
from .suites import SUITE_NAMES, Suite, suite

BASELINE = "feature_score"


def sign_test(wins: int, losses: int) -> float:
    """Exact two-sided binomial p of `wins` against `losses` under p = 1/2 (1.0 with none)."""
    n = wins + losses
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, i) for i in range(min(wins, losses) + 1)) / 2**n
    return min(1.0, 2 * tail)


def episode_key(metric: str, containers: int, fill: float) -> tuple[float, float]:
    """Higher is better: (-containers, fill) where containers count (cut, IMM), else (fill, 0)."""
    return (-containers, fill) if metric in ("ratio", "containers") else (fill, 0.0)


def _row(metric: str, outcomes: Sequence[tuple[int, float, int | None]]) -> float:
    if metric == "ratio":
        return sum(c / (o or 1) for c, _, o in outcomes) / len(outcomes)
    if metric == "fill":
        return 100 * sum(f for _, f, _ in outcomes) / len(outcomes)
    return float(sum(c for c, _, _ in outcomes))


def _unit(unit: tuple[str, str, str, int, int, int]) -> tuple[str, str, list[tuple[int, float, int | None]]]:
    """One row over one suite: (row, suite, [(containers, fill, optimum) per episode])."""
    row, spec, suite_name, count, expert_k, horizon = unit
    warm_up()
    out: list[tuple[int, float, int | None]] = []
    for ep, support in _episodes(suite_name, count):
        if spec == "expert":
            state: ShipmentState = expert_episode(Expert(FeatureScore(), expert_k, horizon), ep, support)
            out.append((state.containers_used, state.fill, ep.optimum))
        else:
            result, _ = run_episode(_policy(spec), ep, support)
            out.append((result.containers_used, result.fill, ep.optimum))
    return row, suite_name, out


def _episodes(name: str, count: int) -> list[tuple[Episode, Any]]:
    if name.startswith("val:"):
        return [mix_episode(item) for item in validation_mix(count, name[4:])]
    s = suite(name)
    return [(ep, s.support) for ep in s.episodes(count=count)]


def _suite(name: str) -> Suite:
    """A reported suite, or a validation kind described as one (cut kinds: ratio, else fill)."""
    if name.startswith("val:"):
        from service.engine import Support

        return Suite(name, f"val {name[4:]}", name, 0, Support.CORNERS, "ratio" if name[4:7] == "cut" else "fill")
    return suite(name)


_MODELS_DIR: list[Path] = []


def _policy(spec: str) -> Any:
    if spec == BASELINE:
        return FeatureScore()
    from service.policies.models import ModelRegistry
    from service.policies.packman import PackMan

    registry = ModelRegistry.load(_MODELS_DIR[0])
    return PackMan(registry, registry.resolve(spec))


def _init(models_dir: Path) -> None:
    _MODELS_DIR[:] = [models_dir]


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m training.ablation", description=__doc__.split("\n\n")[0])
    parser.add_argument("--models-dir", type=Path, required=True)
    parser.add_argument("--models", default="", help="comma list of label=model_id")
    parser.add_argument("--expert", action="store_true", help="add the offline expert's row")
    parser.add_argument("--expert-k", type=int, default=DEFAULT_EXPERT_K)
    parser.add_argument("--expert-horizon", type=int, default=DEFAULT_HORIZON)
    parser.add_argument("--suites", default=",".join(SUITE_NAMES))
    parser.add_argument("--episodes", type=int, default=10, help="first episodes (problems) of each suite")
    parser.add_argument("--jobs", type=int, default=1)
    parser.add_argument("--out", type=Path, default=None, help="write the per-episode outcomes as JSON")
    ns = parser.parse_args(argv)
    rows: dict[str, str] = {BASELINE: BASELINE}
    for item in filter(None, ns.models.split(",")):
        label, _, model_id = item.partition("=")
        rows[label] = model_id or label
    if ns.expert:
        rows["expert"] = "expert"
    every_kind = [f"val:{k}" for k in KIND_NAMES]
    names = [n for part in ns.suites.split(",") for n in (every_kind if part == "val" else [part])]
    suites: list[Suite] = [_suite(n) for n in names]
    units = [(r, spec, s.name, ns.episodes, ns.expert_k, ns.expert_horizon) for r, spec in rows.items() for s in suites]
    results: dict[str, dict[str, list[tuple[int, float, int | None]]]] = {r: {} for r in rows}
    ctx = get_context("spawn")
    with ctx.Pool(ns.jobs, initializer=_init, initargs=(ns.models_dir,)) as pool:
        for row, name, outcomes in pool.imap_unordered(_unit, units):
            results[row][name] = outcomes
            print(f"done {row} {name}", file=sys.stderr, flush=True)
    print(f"episodes per suite: {ns.episodes} (reported suites: evaluation seed 0; val: validation seeds)\n")
    print("| row | " + " | ".join(s.title for s in suites) + " |")
    print("|---|" + "---|" * len(suites))
    for r in rows:
        cells = []
        for s in suites:
            mine, base = results[r][s.name], results[BASELINE][s.name]
            value = _row(s.metric, mine)
            if r == BASELINE:
                cells.append(f"{value:.3f}" if s.metric == "ratio" else f"{value:.1f}")
                continue
            keys = [
                (episode_key(s.metric, c, f), episode_key(s.metric, bc, bf))
                for (c, f, _), (bc, bf, _) in zip(mine, base, strict=True)
            ]
            wins = sum(a > b for a, b in keys)
            losses = sum(a < b for a, b in keys)
            ties = len(keys) - wins - losses
            fmt = f"{value:.3f}" if s.metric == "ratio" else f"{value:.1f}"
            cells.append(f"{fmt} ({wins}/{losses}/{ties}, p {sign_test(wins, losses):.2g})")
        print(f"| {r} | " + " | ".join(cells) + " |")
    if ns.out:
        ns.out.write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
