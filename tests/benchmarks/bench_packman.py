"""PackMan decision time (a script, not a test): prints p50 / p99 in milliseconds.

    .venv/bin/python tests/benchmarks/bench_packman.py [--model ID] [--episodes 2] [--problems 3]

A decision is `PackMan.choose(state, box)`: the candidate policy's top-K ranking (the manifest's
"candidates"), the state reduction and feature rows (its "features"), one ONNX Runtime run over the K
candidates (one intra-op thread). Measured on the registry's default model (or --model, from
--models-dir) for K from its manifest (10), on cut episodes (16 x 80x45x45, seed 0) and on BR1
(thpack1, one 587x233x220 container), each decision timed with perf_counter; the parts (ranking,
features, ORT) are timed separately on the same decisions. The candidate policy's own choose() is
timed on the same states for reference ("heuristic"). Kernels and the session are warmed before timing.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from service.engine import ShipmentState, warm_up
from service.policies import features
from service.policies.models import ModelRegistry
from service.policies.packman import PackMan, candidate_policy
from training.datasets import Episode, cut_episodes, thpack_episodes


def bench(policy: PackMan, episodes: Iterable[Episode]) -> dict[str, np.ndarray]:
    ranker = candidate_policy(policy.candidates)
    times: dict[str, list[float]] = {"decision": [], "rank": [], "features": [], "onnx": [], "heuristic": []}
    for ep in episodes:
        state = ShipmentState(ep.container, ep.max_containers)
        for box in ep.boxes:
            t0 = time.perf_counter()
            p = policy.choose(state, box)
            t1 = time.perf_counter()
            ranker.choose(state, box)
            t2 = time.perf_counter()
            cands = ranker.rank(state, box, policy.k)
            t3 = time.perf_counter()
            rows = features.candidate_features(state, box, cands, policy.reduction, policy.k, policy.feature_set)
            t4 = time.perf_counter()
            if cands:
                policy.q_values(rows)
            t5 = time.perf_counter()
            times["decision"].append(t1 - t0)
            times["heuristic"].append(t2 - t1)
            times["rank"].append(t3 - t2)
            times["features"].append(t4 - t3)
            times["onnx"].append(t5 - t4)
            if p is not None:
                state.place(p)
    return {k: 1e3 * np.array(v) for k, v in times.items()}


def report(title: str, t: dict[str, np.ndarray]) -> None:
    print(f"{title}: {t['decision'].size} decisions")
    for name, values in t.items():
        print(f"  {name:9s} p50 {np.percentile(values, 50):7.3f} ms   p99 {np.percentile(values, 99):7.3f} ms")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--model", default=None)
    parser.add_argument("--episodes", type=int, default=2)
    parser.add_argument("--problems", type=int, default=3)
    parser.add_argument("--models-dir", type=Path, default=None)
    ns = parser.parse_args()
    registry = ModelRegistry.load(ns.models_dir, threads=1)
    model_id = registry.resolve(ns.model)
    policy = PackMan(registry, model_id)
    warm_up()
    features.warm_up()
    bench(policy, cut_episodes(1, seed=99))  # warm the ORT session and caches
    print(f"model {model_id}, reduction {policy.reduction}, features {policy.feature_set}, "
          f"candidates {policy.candidates}, K = {policy.k}")
    report("cut 16 x 80x45x45", bench(policy, cut_episodes(ns.episodes, seed=0)))
    report("BR1 587x233x220", bench(policy, thpack_episodes(1, problems=ns.problems)))


if __name__ == "__main__":
    main()
