"""Planner budgets and fill against search effort, as markdown tables (issue 9's budgets).

    .venv/bin/python tests/benchmarks/bench_planning.py [--episodes 3] [--policy feature_score]

Cases, support "corners", 16 containers of 80 x 45 x 45 with the cut dataset's boxes:
  look-ahead of 5: ms per decision (planning.lookahead, K candidates rolled out over 5 upcoming boxes),
      and the competitive ratio, for K in --ks (the default K is service.planning.LOOKAHEAD_K);
  buffer pick: ms per pick (planning.pick) and the ratio, for buffers in --buffers (the budget: 10);
  free orders of 400 and 5000 cut boxes (max_containers raised to hold them): seconds for the whole
      plan (planning.plan_free with its default budget, and with one ordering only), containers, fill;
  the same for 400 and 5000 boxes of a few repeated kinds (where block building runs).
Targets on the project's 2-core machine: look-ahead of 5 <= 5 ms p50, a pick from 10 <= 10 ms p50,
a free order of 400 boxes <= 1 s and of 5000 <= 10 s.

A script, never a timed test: it prints what it measured and asserts nothing. Timings depend on the
machine's load (quote medians of several runs); packing results are deterministic.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np

from service import planning
from service.engine import Box, ContainerSpec, ShipmentState, warm_up
from service.policies import DEFAULT_POLICY
from training.datasets import Episode, cut_episodes, episodes
from training.evaluate import policy_factory, run_episode
from training.seeds import TUNING_SEED

CUT_CONTAINER = ContainerSpec(80, 45, 45)


def _cut(episodes: int, seed: int) -> list[Episode]:
    return list(cut_episodes(episodes, seed=seed))


def lookahead_rows(policy_name: str, eps: list[Episode], ks: list[int]) -> list[str]:
    rows = ["| K (depth 5) | ms p50 | ms p99 | ratio |", "|---|---|---|---|"]
    for k in ks:
        times, ratios = [], []
        for ep in eps:
            r, t = _lookahead_episode(policy_name, ep, k)
            times.append(t)
            ratios.append(r)
        all_t = np.concatenate(times)
        p50, p99 = np.percentile(all_t, 50), np.percentile(all_t, 99)
        rows.append(f"| {k} | {p50:.3f} | {p99:.3f} | {np.mean(ratios):.3f} |")
    return rows


def _lookahead_episode(policy_name: str, ep: Episode, k: int) -> tuple[float, np.ndarray]:
    policy = policy_factory(policy_name)()
    state = ShipmentState(ep.container, ep.max_containers, "corners")
    times = np.empty(len(ep.boxes))
    for n, box in enumerate(ep.boxes):
        t0 = time.perf_counter()
        p = planning.lookahead(policy, state, box, ep.boxes[n + 1 : n + 6], k=k, depth=5)
        times[n] = (time.perf_counter() - t0) * 1e3
        if p is not None:
            state.place(p)
    assert ep.optimum is not None
    return state.n_open / ep.optimum, times


def buffer_rows(policy_name: str, eps: list[Episode], sizes: list[int]) -> list[str]:
    rows = ["| buffer | ms p50 | ms p99 | ratio |", "|---|---|---|---|"]
    for size in sizes:
        results = [run_episode(policy_factory(policy_name)(), ep, "corners", mode=f"buffer:{size}") for ep in eps]
        all_t = np.concatenate([t for _, t in results])
        ratio = np.mean([r.competitive_ratio for r, _ in results])
        rows.append(f"| {size} | {np.percentile(all_t, 50):.3f} | {np.percentile(all_t, 99):.3f} | {ratio:.3f} |")
    return rows


def order_rows(policy_name: str, counts: list[int], seed: int) -> list[str]:
    rows = [
        "| boxes | budget s | orderings | perturbations | block builds | piloted builds | pattern plans "
        "| column plans | seconds | containers | volume bound | fill % |",
        "|---" * 12 + "|",
    ]
    for count in counts:
        boxes: list[Box] = []
        n_containers = 10
        while len(boxes) < count:
            boxes = list(next(iter(cut_episodes(1, seed=seed, n_containers=n_containers))).boxes)
            n_containers *= 2
        rows += _order_rows(policy_name, CUT_CONTAINER, boxes[:count])
    return rows


def repeated_rows(policy_name: str, counts: list[int], seed: int) -> list[str]:
    """Free orders of a few kinds of boxes, each repeated (an imm-like instance of a tuning seed, its
    kinds cycled up to the count), where block building runs."""
    ep = next(iter(episodes("imm-like", 1, TUNING_SEED + seed)))
    kinds = list(dict.fromkeys(ep.boxes))
    rows = [
        f"{len(kinds)} kinds in {ep.container.length}x{ep.container.width}x{ep.container.height} containers\n",
        "| boxes | budget s | orderings | perturbations | block builds | piloted builds | pattern plans "
        "| column plans | seconds | containers | volume bound | fill % |",
        "|---" * 12 + "|",
    ]
    for count in counts:
        rows += _order_rows(policy_name, ep.container, [kinds[i % len(kinds)] for i in range(count)])
    return rows


def _order_rows(policy_name: str, container: ContainerSpec, boxes: list[Box]) -> list[str]:
    rows = []
    bound = -(-sum(b.volume for b in boxes) // container.volume)
    for budget in (0.0, None):
        state = ShipmentState(container, max(16, 3 * bound), "corners")
        t0 = time.perf_counter()
        plan = planning.plan_free(policy_factory(policy_name)(), state, boxes, seconds=budget)
        seconds = time.perf_counter() - t0
        shown = planning.planners.free_budget(len(boxes)) if budget is None else budget
        rows.append(
            f"| {len(boxes)} | {shown:.2f} | {plan.orderings_tried} | {plan.perturbations_tried} "
            f"| {plan.blocks_tried} | {plan.piloted_tried} | {plan.patterns_tried} | {plan.columns_tried} "
            f"| {seconds:.2f} "
            f"| {plan.containers_used} | {bound} | {100 * plan.fill:.1f} |"
        )
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=3, help="cut episodes for look-ahead and picks")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--policy", default=DEFAULT_POLICY)
    parser.add_argument("--ks", default="1,2,4,8")
    parser.add_argument("--buffers", default="1,3,5,10")
    parser.add_argument("--orders", default="400,5000")
    args = parser.parse_args(argv)
    warm_up()
    eps = _cut(args.episodes, args.seed)
    print(f"# planners, policy {args.policy}, {platform.python_version()}, {os.cpu_count()} CPUs\n")
    print("## look-ahead of 5, 16 x 80x45x45, cut\n")
    print("\n".join(lookahead_rows(args.policy, eps, [int(k) for k in args.ks.split(",")])))
    print("\n## buffer pick, 16 x 80x45x45, cut\n")
    print("\n".join(buffer_rows(args.policy, eps, [int(b) for b in args.buffers.split(",")])))
    print("\n## free orders of cut boxes, 80x45x45 containers (budget 0: one ordering)\n")
    print("\n".join(order_rows(args.policy, [int(c) for c in args.orders.split(",")], args.seed)))
    print("\n## free orders of repeated boxes (block building; budget 0: one ordering)\n")
    print("\n".join(repeated_rows(args.policy, [int(c) for c in args.orders.split(",")], args.seed)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
