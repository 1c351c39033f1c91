"""Tune a scored heuristic's weights on tuning seeds only: feature_score (service/policies/scored.py,
every kernels.FEATURES term and the RERANK_TERMS) or walle (scale-free WallE, its five terms).

    python -m training.tune_policy --out training/tuned/feature_score.json                 # ~15 min, 2 cores
    python -m training.tune_policy --policy walle --out training/tuned/walle.json
    python -m training.tune_policy --grid dead_top=0,0.5,1,2 dead_side=0,0.5,1,2 \
        --out training/tuned/feature_score_dead.json                                    # ~2 min
    python -m training.tune_policy --seed 1000 --grid repeated.g_var=0,0.3 repeated.across=0,-0.3 \
        --out training/tuned/feature_score_repeated_1000.json

Cross-entropy search over the weights of TERMS (kernels.FEATURES, then feature_score's
RERANK_TERMS; feature_score's repeated-flow offsets, scored.REPEATED_OFFSETS, stay as shipped): each
generation samples `population` weight vectors around the mean (the mean
itself included), scores each on the tuning suites, and moves the mean and spread to the `elite`
best. Weight vectors are normalised to unit length (a
score's scale does not change a ranking).

Objective, per weight vector: the weighted mean fill % over the tuning suites, minus the points by
which it falls below the best reference (dbl, hm, first_fit, column_building, walle_seed) on each.

A grid axis `repeated.TERM` sets feature_score's repeated-flow offset of that kernels.FEATURES term
instead of its weight (the offsets not named stay as shipped).

The tuning suites are generated instances with dataset seeds >= TUNING_SEED (cut, rs in its three
settings, parcels, br-like, imm-like, imm-tiling); they never include the OR-Library files (the reported BR and IMM
suites) nor the evaluation seed 0, and `tuning_episodes` refuses a seed below TRAIN_SEED_MIN.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np

from service.engine import Support, kernels, warm_up
from service.policies import FeatureScore, WallE, make_policy
from service.policies.scored import DEFAULT_WEIGHTS, REPEATED_OFFSETS, RERANK_TERMS
from service.policies.walle import FREE_ALPHAS, FREE_TERMS, free_weights

from .datasets import Episode, episodes
from .evaluate import run_episode
from .seeds import TRAIN_SEED_MIN, TUNING_SEED, SeedOverlap

TERMS = (*kernels.FEATURES, *RERANK_TERMS)
"""What the search weighs, in vector order."""
REPEATED = "repeated."
"""Prefix of a grid axis that sets a repeated-flow offset (scored.REPEATED_OFFSETS) instead of a weight."""
REFERENCES = ("dbl", "hm", "first_fit", "column_building", "walle_seed")


@dataclass(frozen=True)
class TuningSuite:
    name: str
    dataset: str
    count: int
    support: Support
    weight: float
    """Share in the objective."""


TUNING_SUITES = (
    TuningSuite("cut", "cut", 6, Support.CORNERS, 1.0),
    TuningSuite("rs_none", "rs", 40, Support.NONE, 1.0),
    TuningSuite("rs_corners", "rs", 40, Support.CORNERS, 1.0),
    TuningSuite("rs_upright", "rs-upright", 40, Support.CORNERS, 1.0),
    TuningSuite("br_like", "br-like", 20, Support.CORNERS, 3.0),
    TuningSuite("parcels", "parcels", 6, Support.CORNERS, 1.0),
    TuningSuite("imm_like", "imm-like", 10, Support.CORNERS, 1.0),
    TuningSuite("imm_tiling", "imm-tiling", 10, Support.CORNERS, 1.0),
)
"""BR-like counts three times: seven of the reported table's thirteen columns are BR. imm-like and imm-tiling (their
fill: the boxes' volume over the containers used) joined at stop 29, with the repeated-flow offsets,
which act on their few-SKU flows; the records of earlier searches were made without them."""

_GENERATED = {"cut", "rs", "rs-upright", "parcels", "br-like", "imm-like", "imm-tiling"}


def tuning_episodes(s: TuningSuite, seed: int) -> list[Episode]:
    """The suite's episodes at a tuning seed; refuses reported data and evaluation seeds."""
    if seed < TRAIN_SEED_MIN:
        raise SeedOverlap(f"tuning seeds must be >= {TRAIN_SEED_MIN} (evaluation uses seed 0); got {seed}")
    if s.dataset not in _GENERATED:
        raise SeedOverlap(f"{s.dataset!r} is reported data, never tuned on")
    return list(episodes(s.dataset, s.count, seed))


_EPISODES: list[list[Episode]] = []


def _init(seed: int, quick: bool) -> None:
    warm_up()
    _EPISODES[:] = [tuning_episodes(s, seed)[: 1 if quick else None] for s in TUNING_SUITES]


Spec = str | tuple[str, tuple[float, ...]] | tuple[str, tuple[float, ...], tuple[float, ...]]
"""A reference policy by name, or (tuned policy, one weight per TERMS entry[, feature_score's repeated-flow
offset per kernels.FEATURES entry; without it the shipped offsets])."""


def _policy(spec: Spec) -> Any:
    if isinstance(spec, str):
        return make_policy(spec)
    name, weights = spec[0], spec[1]
    if name == "walle":
        # WallE's alphas carry the signs of S: -a1 G_var + a2 G_high + a3 G_flush - a4 ij - a5 z
        signed = dict(zip(TERMS, weights, strict=True))
        base = free_weights((1.0, 1.0, 1.0, 1.0, 1.0))
        alphas = tuple(signed[t] * base[kernels.FEATURES.index(t)] for t in FREE_TERMS)
        return WallE(alphas=alphas)
    offsets = (REPEATED_OFFSETS if len(spec) == 2
               else {n: v for n, v in zip(kernels.FEATURES, spec[2], strict=True) if v})
    return FeatureScore(weights=dict(zip(TERMS, weights, strict=True)), repeated=dict(offsets))


def _task(args: tuple[Spec, int, int]) -> tuple[int, float]:
    spec, si, ei = args
    result, _ = run_episode(_policy(spec), _EPISODES[si][ei], TUNING_SUITES[si].support)
    return si, result.fill


def score(pool: Any, spec: Spec, quick: bool = False) -> dict[str, float]:
    """Mean fill % per tuning suite."""
    jobs = [(spec, si, ei) for si, s in enumerate(TUNING_SUITES) for ei in range(1 if quick else s.count)]
    fills: dict[int, list[float]] = {}
    for si, fill in pool.imap_unordered(_task, jobs, chunksize=2):
        fills.setdefault(si, []).append(fill)
    return {s.name: 100 * float(np.mean(fills[si])) for si, s in enumerate(TUNING_SUITES)}


def objective(fills: dict[str, float], refs: dict[str, float]) -> float:
    total = sum(s.weight for s in TUNING_SUITES)
    mean = sum(s.weight * fills[s.name] for s in TUNING_SUITES) / total
    return mean - sum(max(0.0, refs[s.name] - fills[s.name]) for s in TUNING_SUITES)


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m training.tune_policy", description=__doc__.split("\n\n")[0])
    p.add_argument("--policy", choices=["feature_score", "walle"], default="feature_score")
    p.add_argument("--seed", type=int, default=TUNING_SEED, help="dataset seed of the tuning suites")
    p.add_argument("--iterations", type=int, default=14, help="generations")
    p.add_argument("--population", type=int, default=14, help="weight vectors per generation (the mean included)")
    p.add_argument("--elite", type=int, default=4, help="best vectors the next generation is fitted to")
    p.add_argument("--sigma", type=float, default=0.5, help="initial spread of every weight")
    p.add_argument("--start", choices=["shipped", "level"], default="shipped",
                   help="feature_score's first mean: the shipped DEFAULT_WEIGHTS or a lowest-level rule")
    p.add_argument("--rng", type=int, default=0, help="seed of the search's own sampling")
    p.add_argument("--jobs", type=int, default=2, help="worker processes")
    p.add_argument("--quick", action="store_true", help="one episode per suite (a smoke run)")
    p.add_argument("--grid", nargs="+", metavar="TERM=V1,V2,...", default=None,
                   help="instead of the search: the shipped weights with these TERMS set to every combination "
                        "of the listed values (e.g. dead_top=0.5,1,2 dead_side=0.5,1,2), each scored")
    p.add_argument("--out", type=Path, default=Path("runs/tune-feature-score.json"))
    return p.parse_args(argv)


def parse_grid(items: Sequence[str]) -> list[dict[str, float]]:
    """TERM=V1,V2,... items -> every combination, one {term: value} per point, in listed order."""
    axes: list[tuple[str, list[float]]] = []
    for item in items:
        term, sep, listed = item.partition("=")
        offset = term.startswith(REPEATED) and term[len(REPEATED):] in kernels.FEATURES
        if not sep or not (term in TERMS or offset):
            raise ValueError(f"grid axis must be TERM=V1,V2,... with TERM one of {', '.join(TERMS)} or "
                             f"{REPEATED}<one of {', '.join(kernels.FEATURES)}>: {item!r}")
        axes.append((term, [float(v) for v in listed.split(",")]))
    points: list[dict[str, float]] = [{}]
    for term, values in axes:
        points = [point | {term: v} for point in points for v in values]
    return points


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    if args.elite < 1 or args.population <= args.elite or args.iterations < 1:
        print("error: need iterations >= 1 and population > elite >= 1", file=sys.stderr)
        return 2
    try:
        if args.grid is not None:
            parse_grid(args.grid)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    started = time.time()
    names = TERMS
    with get_context("spawn").Pool(args.jobs, initializer=_init, initargs=(args.seed, args.quick)) as pool:
        refs: dict[str, float] = {}
        ref_fills = {}
        for ref in REFERENCES:
            ref_fills[ref] = score(pool, ref, args.quick)
            print(f"reference {ref}: {json.dumps({k: round(v, 2) for k, v in ref_fills[ref].items()})}", flush=True)
            for k, v in ref_fills[ref].items():
                refs[k] = max(refs.get(k, 0.0), v)
        if args.grid is not None:
            return _grid(pool, args, refs, ref_fills, started)
        rng = np.random.default_rng(args.rng)
        mean = np.zeros(len(names))
        if args.policy == "walle":  # the hand-converted seed weights, over WallE's five terms only
            mean[: kernels.N_FEATURES] = free_weights(FREE_ALPHAS)
            tuned = np.array([n in FREE_TERMS for n in names])
        else:  # ij is redundant with x and y when containers fill in order
            if args.start == "shipped":  # warm start: the weights the service ships now
                for name, w in DEFAULT_WEIGHTS.items():
                    mean[names.index(name)] = w
            else:  # a lowest-level start
                for name, w in (("z", -1.0), ("x", -0.1), ("y", -0.01), ("contact", 0.5)):
                    mean[names.index(name)] = w
            tuned = np.array([n != "ij" for n in names])
        std = np.where(tuned, args.sigma, 0.0)
        best: tuple[float, np.ndarray, dict[str, float]] = (float("-inf"), mean, {})
        history = []
        for it in range(args.iterations):
            population = [mean] + [mean + std * rng.standard_normal(len(names)) for _ in range(args.population - 1)]
            scored: list[tuple[float, np.ndarray, dict[str, float]]] = []
            for raw in population:
                unit = raw / np.linalg.norm(raw)
                fills = score(pool, (args.policy, tuple(float(x) for x in unit)), args.quick)
                j = objective(fills, refs)
                scored.append((j, unit, fills))
                if j > best[0]:
                    best = (j, unit, fills)
            scored.sort(key=lambda t: -t[0])
            elite = np.array([v for _, v, _ in scored[: args.elite]])
            mean = elite.mean(axis=0)
            std = np.where(tuned, np.maximum(elite.std(axis=0), 0.03), 0.0)
            history.append({"iteration": it, "best": scored[0][0], "mean_of_elite": float(np.mean(
                [j for j, _, _ in scored[: args.elite]])), "fills": scored[0][2]})
            print(f"generation {it}: best {scored[0][0]:.2f} (so far {best[0]:.2f}) "
                  f"{json.dumps({k: round(v, 1) for k, v in scored[0][2].items()})}", flush=True)
    weights = {n: round(float(x), 4) for n, x, t in zip(names, best[1], tuned, strict=True) if t}
    _write_record(args, started, {
        "weights": weights, "objective": best[0], "fills": best[2], "references": ref_fills,
        "best_reference": refs, "history": history,
    })
    print(f"best weights {json.dumps(weights)}\nwrote {args.out}")
    return 0


def _write_record(args: argparse.Namespace, started: float, record: dict[str, Any]) -> None:
    """The record, with the run's arguments, tuning suites and duration, to args.out."""
    record |= {
        "args": {k: str(v) for k, v in vars(args).items()},
        "suites": [s.__dict__ | {"support": s.support.label} for s in TUNING_SUITES],
        "seconds": time.time() - started,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(record, indent=1))


def _grid(pool: Any, args: argparse.Namespace, refs: dict[str, float], ref_fills: dict[str, Any],
          started: float) -> int:
    """Score the shipped weights with each grid point's terms set; record every point, best first."""
    points: list[dict[str, Any]] = []
    for point in parse_grid(args.grid):
        weights = DEFAULT_WEIGHTS | {t: v for t, v in point.items() if not t.startswith(REPEATED)}
        offsets = REPEATED_OFFSETS | {t[len(REPEATED):]: v for t, v in point.items() if t.startswith(REPEATED)}
        spec = ("feature_score", tuple(weights.get(n, 0.0) for n in TERMS),
                tuple(offsets.get(n, 0.0) for n in kernels.FEATURES))
        fills = score(pool, spec, args.quick)
        j = objective(fills, refs)
        points.append({"set": point, "objective": j, "fills": fills})
        print(f"{json.dumps(point)}: objective {j:.3f} {json.dumps({k: round(v, 2) for k, v in fills.items()})}",
              flush=True)
    points.sort(key=lambda t: -float(t["objective"]))
    _write_record(args, started, {
        "grid": points, "base_weights": DEFAULT_WEIGHTS, "base_repeated": REPEATED_OFFSETS, "references": ref_fills,
        "best_reference": refs,
    })
    print(f"best point {json.dumps(points[0]['set'])}\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
