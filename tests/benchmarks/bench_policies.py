"""Decision-time benchmark: p50 / p99 milliseconds per box, per policy, as a markdown table.

    .venv/bin/python tests/benchmarks/bench_policies.py [--episodes 3] [--problems 20]

Cases (the issue's "Speed" section):
  (a) cut: 16 containers of 80 x 45 x 45 (the seed's line of containers), boxes of the cut
      dataset (10 containers' worth per episode), `--episodes` episodes;
  (b) br1: one BR container 587 x 233 x 220 with the boxes of thpack1 (BR1), `--problems` problems.
Policies: feature_score, forecast (the default: feature_score following a block plan on (b); on (a),
with its 16 containers, feature_score itself), walle (scale-free) and walle_seed, walle:cells, the dbl and hm
references and the three baselines.

A script, never a timed test: it prints what it measured and asserts nothing. The run goes through
training.evaluate's core (the same timed span: policy.choose alone, kernels warmed first), support
rule "corners". Numbers depend on the machine's load: quote medians of several runs.
Targets on the project's 2-core machine: the default policy's p50 <= 0.5 ms on (a), <= 3 ms on (b).
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
from typing import Any

from service.policies import DEFAULT_POLICY
from training.datasets import cut_episodes, thpack_episodes
from training.evaluate import evaluate, policy_factories

POLICIES = (
    "feature_score", "forecast", "walle", "walle_seed", "walle:cells", "dbl", "hm", "first_fit", "floor_building",
    "column_building",
)
TARGET_P50_MS = {"cut": 0.5, "br1": 3.0}
"""The default policy's p50 targets per case, printed next to its rows."""


def _median(runs: list[list[dict[str, Any]]], policy_index: int, field: str) -> float:
    """Median over repeated runs of one policy's summary field."""
    return float(statistics.median(run[policy_index][field] for run in runs))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=3, help="cut episodes for case (a), default 3")
    parser.add_argument("--problems", type=int, default=20, help="thpack1 problems for case (b), default 20")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--policies", default=",".join(POLICIES))
    parser.add_argument("--repeat", type=int, default=1, help="runs per case; the table shows the median over runs")
    args = parser.parse_args(argv)
    if args.repeat < 1:
        parser.error("--repeat must be >= 1")

    factories = policy_factories(args.policies.split(","))
    cases = {
        "cut": ("(a) 16 x 80x45x45, cut", list(cut_episodes(args.episodes, args.seed, max_containers=16))),
        "br1": ("(b) 587x233x220, thpack1", list(thpack_episodes(1, args.problems, args.seed))),
    }
    print(f"python {platform.python_version()}, {platform.machine()}, {os.cpu_count()} CPUs, support corners, "
          f"seed {args.seed}, median of {args.repeat} run(s)\n")
    print("| case | policy | decisions | p50 ms | p99 ms | mean ms | target p50 ms | fill % |")
    print("|---|---|---|---|---|---|---|---|")
    for key, (label, eps) in cases.items():
        runs = [evaluate(factories, eps, "corners").summaries() for _ in range(args.repeat)]
        for i, s in enumerate(runs[0]):
            p50, p99, mean = (_median(runs, i, f) for f in ("decision_ms_p50", "decision_ms_p99", "decision_ms_mean"))
            target = f"{TARGET_P50_MS[key]:g}" if s["policy"] == DEFAULT_POLICY else ""
            print(
                f"| {label} | {s['policy']} | {s['decisions']} | {p50:.3f} | {p99:.3f} | {mean:.3f} | {target} "
                f"| {100 * s['fill_mean']:.1f} |",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
