"""Evaluation harness: run policies over dataset episodes, measure packing quality and decision time.

    python -m training.evaluate                       # every suite (SUITES), the table the README carries
    python -m training.evaluate --suites cut,br1 --policies dbl,walle
    python -m training.evaluate --dataset cut --episodes 20 \\
        --policies first_fit,floor_building,column_building,walle
    python -m training.evaluate --dataset br1 --episodes 2 --policies feature_score --render runs/pictures

The core is `evaluate(policy_factories, episodes, support) -> EvalResults`, importable by the
PackMan training code for its learning curve and manifest; the CLI around it prints a markdown
table, writes `results.json` and `chart.png` into --out.

Protocol, per policy and episode: a fresh ShipmentState(ep.container, ep.max_containers, support)
and a fresh policy from its factory; for each box in arrival order, `policy.choose(state, box)` is
timed with time.perf_counter (the decision time: nothing else is inside the timed span) and its
answer applied with `state.place(p, box)` (the box for its weight), which is the only feasibility
check made here (the engine refuses an infeasible placement; an evaluation that meets one stops
with PolicyError instead of counting it). Correctness proofs belong to tests/checker.py, in the tests.

Decisions made where the task is silent:
- A box the policy answers None for is "unplaced". With `ep.stop_at_first_unplaced` (rs, the PCT
  protocol) the episode ends there; the boxes after it are "not offered" and are not counted as
  unplaced, so on rs `unplaced` is 0 or 1 per episode. Elsewhere (cut, thpack) the run goes on with
  the next box and every box that fits nowhere counts.
- A box that fits no orientation of even an empty container (the engine raises InvalidInput from
  `choose`) is counted as unplaced like a None answer; its (short) decision time is recorded too.
- The placement's extent must be one of the box's own orientations (Box.orientations, the
  engine's list); place() cannot know the box, so this is checked here, as a data check.
- fill = placed box volume / (containers used x container volume), 0 when no container was
  opened; competitive ratio = containers used / optimum, only for episodes whose optimum is known
  (the cut set); the summary's ratio is the mean over those episodes, None (printed "-") if none.
- Summary means are over episodes; decision-time percentiles are over all decisions of all
  episodes of that policy (numpy's linear interpolation), in milliseconds.
- The engine's kernels are warmed (service.engine.warm_up) and each policy makes one untimed
  decision on a throwaway state (the first episode's first box) before its timed run, so
  compile / cache-load / lazy set-up time never lands in a decision.
- `--render DIR` (with --dataset) writes DIR/<policy>/<episode>-c<k>.svg, the isometric drawing of each
  container k the episode used, in its final state (service.render, as GET …/render.svg draws it). A box's
  seq is its place in the loading order (1, 2, ...), its label "box <n>" its arrival index in the episode.
- Policy names: the HEURISTICS of service.policies, plus "forecast" (service.planning.forecast),
  "walle:cells" (WallE(search="cells")), "walle:lined_up" (WallE(containers="lined_up")) and "packman"
  (service.policies.packman.PackMan over ModelRegistry.load(), model --model or the registry default;
  imported only when asked for, so the harness runs without it).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import importlib
import json
import sys
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from service import planning
from service.engine import Box, InvalidInput, Placement, ShipmentState, Support, warm_up
from service.planning.forecast import Forecast
from service.policies import DEFAULT_POLICY, FORECAST, HEURISTICS, Policy, WallE, make_policy
from service.render import DrawnBox, render_container_svg

from . import plots
from .datasets import DATASETS, Episode, episodes
from .seeds import EVAL_SEED
from .suites import SUITE_NAMES, SUITES, Suite, suite

PolicyFactory = Callable[[], Policy]
"""Builds a fresh policy; called once per episode."""


class PolicyError(RuntimeError):
    """A policy proposed a placement the engine refuses, or one that is not an orientation of the box."""


# -- results -----------------------------------------------------------------------------------------


_PLACEMENT_FIELDS = ("placements", "placed_indices")
"""EpisodeResult fields written to JSON only when kept."""


@dataclass(frozen=True)
class EpisodeResult:
    """One policy on one episode. Volumes in cm^3 (grid cells), times in milliseconds."""

    episode: str
    boxes_total: int
    """Boxes in the episode."""
    boxes_offered: int
    """Boxes handed to the policy (fewer than boxes_total when the episode stopped early)."""
    boxes_placed: int
    boxes_unplaced: int
    """Offered boxes that fit nowhere."""
    containers_used: int
    max_containers: int
    optimum: int | None
    """Known optimal number of containers, else None."""
    placed_volume: int
    """Sum of the placed boxes' volumes, cm^3."""
    box_volume: int
    """Sum of all the episode's boxes' volumes, cm^3."""
    container_volume: int
    """Volume of one container, cm^3."""
    decision_ms_p50: float | None
    decision_ms_p99: float | None
    seconds: float
    """Wall time of the whole episode (decisions and state updates)."""
    placements: tuple[Placement, ...] = ()
    """The applied placements in order, kept only when asked for (keep_placements)."""
    placed_indices: tuple[int, ...] = ()
    """With placements: the arrival index of each placement's box in episode.boxes."""
    used_volume: int | None = None
    """With container types: the volume of the containers used, by their types (None: one type)."""
    cost: float | None = None
    """With container types: what the containers used cost."""

    @property
    def fill(self) -> float:
        if self.containers_used == 0:
            return 0.0
        if self.used_volume is not None:
            return self.placed_volume / self.used_volume
        return self.placed_volume / (self.containers_used * self.container_volume)

    @property
    def competitive_ratio(self) -> float | None:
        if self.optimum is None:
            return None
        return self.containers_used / self.optimum

    def to_json(self) -> dict[str, Any]:
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name not in _PLACEMENT_FIELDS}
        out["fill"] = self.fill
        out["competitive_ratio"] = self.competitive_ratio
        if self.placements:
            out["placements"] = [[p.container, p.x, p.y, p.z, p.dx, p.dy, p.dz] for p in self.placements]
            out["placed_indices"] = list(self.placed_indices)
        return out


def _percentile(values: np.ndarray, q: float) -> float | None:
    return float(np.percentile(values, q)) if values.size else None


def _mean(values: Sequence[float]) -> float | None:
    return float(np.mean(values)) if values else None


@dataclass
class PolicyResult:
    """One policy over all episodes. decision_ms: every decision's time, float64, milliseconds."""

    name: str
    episodes: list[EpisodeResult] = field(default_factory=list)
    decision_ms: np.ndarray = field(default_factory=lambda: np.empty(0, dtype=np.float64))

    def summary(self) -> dict[str, Any]:
        eps = self.episodes
        ratios = [r for r in (e.competitive_ratio for e in eps) if r is not None]
        return {
            "policy": self.name,
            "episodes": len(eps),
            "containers_used_mean": _mean([e.containers_used for e in eps]),
            "competitive_ratio_mean": _mean(ratios),
            "fill_mean": _mean([e.fill for e in eps]),
            "fill_std": float(np.std([e.fill for e in eps])) if eps else None,
            "boxes_placed_mean": _mean([e.boxes_placed for e in eps]),
            "boxes_unplaced_mean": _mean([e.boxes_unplaced for e in eps]),
            "decisions": int(self.decision_ms.size),
            "decision_ms_p50": _percentile(self.decision_ms, 50),
            "decision_ms_p99": _percentile(self.decision_ms, 99),
            "decision_ms_mean": float(self.decision_ms.mean()) if self.decision_ms.size else None,
            "seconds": float(sum(e.seconds for e in eps)),
            **({"cost_mean": _mean([e.cost for e in eps if e.cost is not None])} if any(
                e.cost is not None for e in eps) else {}),
        }


@dataclass
class EvalResults:
    support: Support
    policies: dict[str, PolicyResult]

    def summaries(self) -> list[dict[str, Any]]:
        return [p.summary() for p in self.policies.values()]

    def to_json(self) -> dict[str, Any]:
        return {
            "support": self.support.label,
            "summary": {name: p.summary() for name, p in self.policies.items()},
            "episodes": {name: [e.to_json() for e in p.episodes] for name, p in self.policies.items()},
        }


# -- the core ----------------------------------------------------------------------------------------


def _check_orientation(box: Box, p: Placement) -> None:
    extent = (p.dx, p.dy, p.dz)
    if not any((o.dx, o.dy, o.dz) == extent for o in box.orientations):
        allowed = [(o.dx, o.dy, o.dz) for o in box.orientations]
        raise PolicyError(f"extent {extent} is not an orientation of box {box}; allowed: {allowed}")


MODE_KINDS = ("online", "lookahead", "buffer", "order-given", "order-free")


@dataclass(frozen=True)
class Mode:
    """How the boxes reach the policy (service.planning serves the same planners):

    - online: one box at a time, nothing known ahead (`policy.choose`);
    - lookahead:N: the box in hand and the next N boxes of the episode (`planning.lookahead`);
    - buffer:K: K boxes within reach; `planning.pick` places one, the next box of the episode refills;
    - order-given: the whole episode as one order in its own sequence (`planning.plan_given`);
    - order-free: the whole episode as one order, the sequence chosen by the planner (`planning.plan_free`).
    """

    kind: str = "online"
    n: int = 0

    @classmethod
    def parse(cls, text: str | Mode) -> Mode:
        if isinstance(text, Mode):
            return text
        kind, _, arg = text.strip().partition(":")
        if kind not in MODE_KINDS:
            raise ValueError(f"unknown mode {text!r}; known: online, lookahead:N, buffer:K, order-given, order-free")
        needs_n = kind in ("lookahead", "buffer")
        if needs_n != bool(arg):
            what = f"needs a count, e.g. {kind}:5" if needs_n else "takes no count"
            raise ValueError(f"mode {kind!r} {what}")
        n = 0
        if needs_n:
            if not arg.isdigit() or not 1 <= int(arg) <= 32:
                raise ValueError(f"mode {text!r}: the count must be an integer 1..32")
            n = int(arg)
        return cls(kind, n)

    @property
    def label(self) -> str:
        return f"{self.kind}:{self.n}" if self.n else self.kind


ONLINE = Mode()


def _fits_empty(episode: Episode, box: Box) -> bool:
    try:
        box.fitting_extents(episode.container)
    except InvalidInput:
        return False
    return True


def run_episode(
    policy: Policy,
    episode: Episode,
    support: Support | str = Support.CORNERS,
    keep_placements: bool = False,
    mode: Mode | str = ONLINE,
) -> tuple[EpisodeResult, np.ndarray]:
    """Run one episode; returns its result and every decision's time (float64 ms, in decision order).

    Decisions: one per box (online, lookahead), one per pick (buffer), one per whole order (order-*).
    """
    mode = Mode.parse(mode)
    state = ShipmentState(episode.container, episode.max_containers, support, episode.types)
    boxes = episode.boxes
    times: list[float] = []
    offered = unplaced = 0
    placed_indices: list[int] = []
    started = time.perf_counter()

    def apply(n: int, p: Placement, kind: int | None = None) -> None:
        try:
            _check_orientation(boxes[n], p)
            state.place(p, boxes[n], kind)
        except (InvalidInput, PolicyError) as exc:
            raise PolicyError(f"policy {policy.name!r}, episode {episode.name}, box #{n}: {exc}") from exc
        placed_indices.append(n)

    if mode.kind in ("online", "lookahead"):
        for n, box in enumerate(boxes):
            t0 = time.perf_counter()
            try:
                if mode.kind == "online":
                    p = policy.choose(state, box)
                else:
                    p = planning.lookahead(policy, state, box, boxes[n + 1 : n + 1 + mode.n], depth=mode.n)
            except InvalidInput:
                p = None  # larger than the container in every allowed orientation
            times.append((time.perf_counter() - t0) * 1e3)
            offered += 1
            if p is None:
                unplaced += 1
                if episode.stop_at_first_unplaced:
                    break
                continue
            apply(n, p)
    elif mode.kind == "buffer":
        # a box that fits no empty container never enters the buffer: unplaced on arrival
        arrivals = iter(range(len(boxes)))
        buffer: list[int] = []
        stopped = False

        def refill() -> None:
            nonlocal offered, unplaced
            while len(buffer) < mode.n:
                n = next(arrivals, None)
                if n is None:
                    return
                offered += 1
                if _fits_empty(episode, boxes[n]):
                    buffer.append(n)
                else:
                    unplaced += 1

        refill()
        while buffer and not stopped:
            t0 = time.perf_counter()
            choice = planning.pick(policy, state, [boxes[n] for n in buffer])
            times.append((time.perf_counter() - t0) * 1e3)
            if choice is None:
                if episode.stop_at_first_unplaced:
                    unplaced += len(buffer)  # none of them fits: the episode ends here
                    stopped = True
                    break
                buffer.pop(0)  # the oldest box is given up, the next one comes
                unplaced += 1
            else:
                apply(buffer.pop(choice.index), choice.placement)
            refill()
    else:
        t0 = time.perf_counter()
        if mode.kind == "order-given":
            plan = planning.plan_given(policy, state, boxes)
        else:
            plan = planning.plan_free(policy, state, boxes)
        times.append((time.perf_counter() - t0) * 1e3)
        steps = plan.steps
        offered, unplaced = len(boxes), len(plan.unplaced)
        if mode.kind == "order-given" and episode.stop_at_first_unplaced and plan.unplaced:
            first = plan.unplaced[0]  # the listed order's protocol: the episode ends at that box
            steps = tuple(s for s in steps if s[0] < first)
            offered, unplaced = first + 1, 1
        kinds = None if plan.state.uniform else plan.state.kinds  # the types the plan chose (container types)
        for n, p in steps:
            apply(n, p, None if kinds is None else kinds[p.container])
    seconds = time.perf_counter() - started
    result = EpisodeResult(
        episode=episode.name,
        boxes_total=len(boxes),
        boxes_offered=offered,
        boxes_placed=state.boxes_placed,
        boxes_unplaced=unplaced,
        containers_used=state.containers_used,
        max_containers=episode.max_containers,
        optimum=episode.optimum,
        placed_volume=int(state.packed_volume.sum()),
        box_volume=episode.box_volume,
        container_volume=episode.container.volume,
        decision_ms_p50=_percentile(np.asarray(times), 50),
        decision_ms_p99=_percentile(np.asarray(times), 99),
        seconds=seconds,
        placements=tuple(state.placements) if keep_placements else (),
        placed_indices=tuple(placed_indices) if keep_placements else (),
        used_volume=None if state.uniform else sum(state.types[k].volume for k in state.kinds),
        cost=None if state.uniform else state.cost,
    )
    return result, np.asarray(times, dtype=np.float64)


def _warm(policy: Policy, episode: Episode, support: Support) -> None:
    """One untimed decision on a throwaway state, so a policy's own lazy set-up (numba kernels
    outside the engine, model sessions) never lands in a timed decision."""
    if not episode.boxes:
        return
    # an oversize first box leaves nothing to warm with; run_episode counts it as unplaced
    with contextlib.suppress(InvalidInput):
        policy.choose(ShipmentState(episode.container, episode.max_containers, support), episode.boxes[0])


def evaluate(
    policy_factories: Mapping[str, PolicyFactory],
    episodes: Iterable[Episode],
    support: Support | str = Support.CORNERS,
    *,
    keep_placements: bool = False,
    progress: bool = False,
    mode: Mode | str = ONLINE,
) -> EvalResults:
    """Run every policy over every episode (the same episodes, in the same order, for each policy).

    policy_factories: display name -> factory building a fresh policy (called once per episode).
    progress: show a tqdm bar on stderr (one step per policy x episode) when stderr is a terminal.
    """
    support = Support.parse(support)
    episode_list = list(episodes)
    warm_up()
    results: dict[str, PolicyResult] = {}
    bar = None
    if progress:
        from tqdm import tqdm

        # disable=None: no bar when stderr is not a terminal (logs, CI), where it would only add noise
        total = len(policy_factories) * len(episode_list)
        bar = tqdm(total=total, file=sys.stderr, unit="episode", leave=False, disable=None)
    try:
        for name, factory in policy_factories.items():
            if episode_list:
                _warm(factory(), episode_list[0], support)
            per_episode: list[EpisodeResult] = []
            times: list[np.ndarray] = []
            for ep in episode_list:
                if bar is not None:
                    bar.set_description(f"{name} {ep.name}")
                result, t = run_episode(factory(), ep, support, keep_placements, mode)
                per_episode.append(result)
                times.append(t)
                if bar is not None:
                    bar.update(1)
            all_times = np.concatenate(times) if times else np.empty(0, dtype=np.float64)
            results[name] = PolicyResult(name, per_episode, all_times)
    finally:
        if bar is not None:
            bar.close()
    return EvalResults(support, results)


# -- policies by name ---------------------------------------------------------------------------------

VARIANTS: dict[str, Callable[[], Policy]] = {
    FORECAST: Forecast,
    "walle:cells": lambda: WallE(search="cells"),
    "walle:lined_up": lambda: WallE(containers="lined_up"),
}
"""Named variants beyond service.policies.HEURISTICS (forecast: a policy name the API serves too)."""


def _packman_factory(model: str | None) -> PolicyFactory:
    # Imported here, not at module level: the PackMan policy and onnxruntime models are optional,
    # and the heuristics must evaluate without them.
    try:
        packman = importlib.import_module("service.policies.packman")
    except ImportError as exc:
        raise ValueError(f"policy 'packman' is not available: {exc}") from exc
    from service.policies.models import ModelRegistry

    registry = ModelRegistry.load()
    model_id = registry.resolve(model)  # raises ModelUnavailable (an InvalidInput) with the reason

    def factory() -> Policy:
        # as served (PolicySet): the model follows forecast's plan where the flow admits one
        policy: Policy = Forecast(packman.PackMan(registry, model_id), name="packman")
        return policy

    return factory


def policy_factory(spec: str, model: str | None = None) -> PolicyFactory:
    """A factory for a policy name: a heuristic, a VARIANTS entry, or "packman" (with --model)."""
    if spec in HEURISTICS:
        return lambda: make_policy(spec)
    if spec in VARIANTS:
        return VARIANTS[spec]
    if spec == "packman":
        return _packman_factory(model)
    known = [*HEURISTICS, *VARIANTS, "packman"]
    raise ValueError(f"unknown policy {spec!r}; known: {', '.join(known)}")


def policy_factories(specs: Iterable[str], model: str | None = None) -> dict[str, PolicyFactory]:
    factories: dict[str, PolicyFactory] = {}
    for spec in specs:
        if spec in factories:
            raise ValueError(f"policy {spec!r} is listed twice")
        factories[spec] = policy_factory(spec, model)
    if not factories:
        raise ValueError("no policy given")
    return factories


# -- reporting ------------------------------------------------------------------------------------------


def _fmt(value: float | None, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def format_table(summaries: Sequence[dict[str, Any]]) -> str:
    """A markdown table, one row per policy."""
    header = (
        "| policy | episodes | containers used | competitive ratio | fill % | placed | unplaced "
        "| decision ms p50 | decision ms p99 |"
    )
    lines = [header, "|" + "---|" * 9]
    for s in summaries:
        fill = None if s["fill_mean"] is None else 100 * s["fill_mean"]
        lines.append(
            f"| {s['policy']} | {s['episodes']} | {_fmt(s['containers_used_mean'], '.2f')} "
            f"| {_fmt(s['competitive_ratio_mean'], '.3f')} | {_fmt(fill, '.1f')} "
            f"| {_fmt(s['boxes_placed_mean'], '.1f')} | {_fmt(s['boxes_unplaced_mean'], '.2f')} "
            f"| {_fmt(s['decision_ms_p50'], '.3f')} | {_fmt(s['decision_ms_p99'], '.3f')} |"
        )
    return "\n".join(lines)


# -- suites -------------------------------------------------------------------------------------------


def suite_cell(results: PolicyResult, metric: str) -> dict[str, Any]:
    """A policy's summary on one suite plus its headline figure (suites.Metric)."""
    summary = results.summary()
    eps = results.episodes
    if metric == "ratio":
        value = summary["competitive_ratio_mean"]
    elif metric == "fill":
        value = None if summary["fill_mean"] is None else 100 * summary["fill_mean"]
    else:
        value = float(sum(e.containers_used for e in eps))
    summary["value"] = value
    summary["containers_total"] = int(sum(e.containers_used for e in eps))
    summary["unplaced_total"] = int(sum(e.boxes_unplaced for e in eps))
    return summary


def _run_suite_unit(
    unit: tuple[str, str | None, str, int | None, int, str],
) -> tuple[str, str, dict[str, Any]]:
    """One policy over one suite (a process-pool task)."""
    spec, model, suite_name, count, seed, mode = unit
    s = suite(suite_name)
    result = evaluate({spec: policy_factory(spec, model)}, s.episodes(seed, count), s.support, mode=mode)
    return spec, suite_name, suite_cell(result.policies[spec], s.metric)


def run_suites(
    specs: Sequence[str],
    suite_list: Sequence[Suite],
    *,
    model: str | None = None,
    count: int | None = None,
    seed: int = EVAL_SEED,
    jobs: int = 1,
    progress: bool = False,
    mode: Mode | str = ONLINE,
) -> dict[str, dict[str, dict[str, Any]]]:
    """Every policy over every suite: {policy: {suite: summary with "value"}}. `count` overrides the
    suites' episode counts (smoke runs); `jobs` > 1 runs (policy, suite) pairs in worker processes,
    each with its own warmed kernels (decision times then share the cores: read them from jobs=1).
    `mode` (Mode) says how the boxes reach every policy; the keys stay the policy names."""
    mode_label = Mode.parse(mode).label
    for spec in specs:
        policy_factory(spec, model)  # refuse an unknown name before any work starts
    units = [(spec, model, s.name, count, seed, mode_label) for spec in specs for s in suite_list]
    cells: dict[str, dict[str, dict[str, Any]]] = {spec: {} for spec in specs}
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(units), file=sys.stderr, unit="suite", leave=False, disable=None)
    try:
        if jobs > 1:
            import multiprocessing

            with multiprocessing.get_context("spawn").Pool(jobs) as pool:
                for spec, name, cell in pool.imap_unordered(_run_suite_unit, units):
                    cells[spec][name] = cell
                    if bar is not None:
                        bar.update(1)
        else:
            for unit in units:
                spec, name, cell = _run_suite_unit(unit)
                cells[spec][name] = cell
                if bar is not None:
                    bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    return cells


def _br_mean(row: Mapping[str, dict[str, Any]]) -> float | None:
    values = [row[f"br{n}"]["value"] for n in range(1, 8) if f"br{n}" in row]
    return float(np.mean(values)) if len(values) == 7 else None


def format_suite_table(
    cells: Mapping[str, Mapping[str, dict[str, Any]]], suite_list: Sequence[Suite], mode: Mode | str = ONLINE
) -> str:
    """One markdown row per policy, one column per suite (plus the BR1-7 mean when all seven ran) and
    the decision-time p50 on cut and BR1 where they ran (for an order mode: of the whole order). A mode
    other than online is named after the policy."""
    label = Mode.parse(mode).label
    suffix = "" if label == ONLINE.label else f" {label}"
    with_br = all(any(s.name == f"br{n}" for s in suite_list) for n in range(1, 8))
    headers = [s.title for s in suite_list] + (["BR mean %"] if with_br else [])
    timed = [s for s in suite_list if s.name in ("cut", "br1")]
    headers += [f"ms p50 {s.name}" for s in timed]
    lines = ["| policy | " + " | ".join(headers) + " |", "|---" * (len(headers) + 1) + "|"]
    for spec, row in cells.items():
        values = []
        for s in suite_list:
            v = row[s.name]["value"]
            values.append(_fmt(v, ".3f" if s.metric == "ratio" else ".0f" if s.metric == "containers" else ".1f"))
        if with_br:
            values.append(_fmt(_br_mean(row), ".1f"))
        values += [_fmt(row[s.name]["decision_ms_p50"], ".3f") for s in timed]
        lines.append(f"| {spec}{suffix} | " + " | ".join(values) + " |")
    return "\n".join(lines)


# -- command line ---------------------------------------------------------------------------------------


def load_episodes(dataset: str, count: int, seed: int, max_containers: int | None = None) -> list[Episode]:
    """The dataset's first `count` episodes (thpack: problems), max_containers overridden if given."""
    if count < 1:
        raise ValueError("--episodes must be >= 1")
    eps = list(episodes(dataset, count, seed))
    if max_containers is not None:
        if max_containers < 1:
            raise ValueError("--max-containers must be >= 1")
        eps = [dataclasses.replace(ep, max_containers=max_containers) for ep in eps]
    return eps


DEFAULT_SUITE_POLICIES = (
    "dbl", "hm", "first_fit", "column_building", "walle_seed", "walle", "packman", "feature_score", DEFAULT_POLICY,
)
"""The rows of the README's suite table: the references, the seed's heuristics, PackMan, feature_score (the
ranking forecast stands on) and the default (forecast)."""


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="python -m training.evaluate", description=__doc__.split("\n\n")[0])
    parser.add_argument("--suites", default=None,
                        help="comma list of suites (default: all): " + ", ".join(SUITE_NAMES))
    parser.add_argument("--dataset", default=None,
                        help="one dataset instead of the suites: " + ", ".join(DATASETS))
    parser.add_argument("--episodes", type=int, default=None,
                        help="episodes (thpack: problems); with --dataset default 20, with suites each suite's own")
    parser.add_argument("--seed", type=int, default=EVAL_SEED)
    parser.add_argument("--support", default=None, choices=[s.label for s in Support],
                        help="with --dataset (default corners); each suite has its own")
    parser.add_argument(
        "--policies", default=None,
        help="comma list (default: " + ",".join(DEFAULT_SUITE_POLICIES) + "; with --dataset "
        "first_fit,floor_building,column_building,walle): " + ", ".join([*HEURISTICS, *VARIANTS, "packman"]),
    )
    parser.add_argument("--model", default=None, help="PackMan model id (default: the registry's default)")
    parser.add_argument("--out", type=Path, default=None, help="output folder (default runs/eval-<dataset>-<UTC time>)")
    parser.add_argument("--max-containers", type=int, default=None, help="override the dataset's container limit")
    parser.add_argument("--save-placements", action="store_true", help="also write every placement into the JSON")
    parser.add_argument("--render", type=Path, default=None, metavar="DIR",
                        help="with --dataset: write the SVG of each final container of each episode into DIR")
    parser.add_argument("--mode", default="online",
                        help="how boxes arrive: online | lookahead:N | buffer:K | order-given | order-free")
    parser.add_argument("--jobs", type=int, default=1, help="suites: worker processes (decision times: use 1)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    return parser.parse_args(argv)


def _specs(text: str) -> list[str]:
    return [s.strip() for s in text.split(",") if s.strip()]


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    if args.dataset is None:
        return _main_suites(args)
    try:
        factories = policy_factories(_specs(args.policies or "first_fit,floor_building,column_building,walle"),
                                     args.model)
        eps = load_episodes(args.dataset, 20 if args.episodes is None else args.episodes, args.seed,
                            args.max_containers)
        mode = Mode.parse(args.mode)
    except (ValueError, OSError) as exc:  # InvalidInput is a ValueError
        print(f"error: {exc}", file=sys.stderr)
        return 2
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
    out: Path = args.out or Path("runs") / f"eval-{args.dataset}-{stamp}"
    out.mkdir(parents=True, exist_ok=True)

    progress = not args.no_progress
    support = args.support or "corners"
    keep = args.save_placements or args.render is not None
    results = evaluate(factories, eps, support, keep_placements=keep, progress=progress, mode=mode)

    title = f"{args.dataset}: {len(eps)} episodes, seed {args.seed}, support {support}, mode {mode.label}"
    print(f"## {title}\n")
    print(format_table(results.summaries()))
    document = {
        "config": {
            "dataset": args.dataset, "episodes": len(eps), "seed": args.seed, "support": support,
            "policies": list(factories), "model": args.model, "max_containers": args.max_containers,
            "mode": mode.label, "created": stamp,
        },
        **results.to_json(),
    }
    (out / "results.json").write_text(json.dumps(document, indent=1))
    episodes_run = [e for p in results.policies.values() for e in p.episodes]
    plots.policy_chart(results.summaries(), episodes_run, out / "chart.png", title)
    print(f"\nwrote {out / 'results.json'} and {out / 'chart.png'}")
    if args.render is not None:
        written = render_episodes(results, eps, args.render)
        print(f"wrote {len(written)} container drawings into {args.render}")
    return 0


def render_episodes(results: EvalResults, episodes: Sequence[Episode], folder: Path) -> list[Path]:
    """The SVG of every container of every episode of every policy, final state (see the module notes)."""
    written = []
    for policy, result in results.policies.items():
        target = folder / _file_name(policy)
        target.mkdir(parents=True, exist_ok=True)
        for er, episode in zip(result.episodes, episodes, strict=True):  # evaluate keeps the episodes' order
            container = episode.container
            drawn = [DrawnBox(seq, f"box {n}", p)
                     for seq, (n, p) in enumerate(zip(er.placed_indices, er.placements, strict=True), start=1)]
            for k in range(er.containers_used):
                boxes = [b for b, p in zip(drawn, er.placements, strict=True) if p.container == k]
                fill = sum(b.at.volume for b in boxes) / container.volume
                title = f"{policy}, {er.episode}: container {k} of {er.containers_used}, {len(boxes)} boxes, " \
                        f"fill {100 * fill:.1f} %"
                path = target / f"{_file_name(er.episode)}-c{k}.svg"
                path.write_text(render_container_svg(container, boxes, title=title))
                written.append(path)
    return written


def _file_name(text: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in text)


def _main_suites(args: argparse.Namespace) -> int:
    try:
        if args.support is not None or args.max_containers is not None or args.save_placements or args.render:
            raise ValueError("--support, --max-containers, --save-placements and --render go with --dataset")
        suite_list = [suite(n) for n in _specs(args.suites)] if args.suites else list(SUITES)
        if not suite_list:
            raise ValueError("no suite given")
        specs = _specs(args.policies) if args.policies else list(DEFAULT_SUITE_POLICIES)
        policy_factories(specs, args.model)  # unknown or repeated names
        if args.episodes is not None and args.episodes < 1:
            raise ValueError("--episodes must be >= 1")
        if args.jobs < 1:
            raise ValueError("--jobs must be >= 1")
        mode = Mode.parse(args.mode)
    except (ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
    out: Path = args.out or Path("runs") / f"eval-suites-{stamp}"
    out.mkdir(parents=True, exist_ok=True)
    cells = run_suites(specs, suite_list, model=args.model, count=args.episodes, seed=args.seed, jobs=args.jobs,
                       progress=not args.no_progress, mode=mode)
    print(f"## suites, seed {args.seed}, mode {mode.label}\n")
    print(format_suite_table(cells, suite_list, mode))
    document = {
        "config": {
            "suites": [s.name for s in suite_list], "episodes": args.episodes, "seed": args.seed,
            "policies": specs, "model": args.model, "jobs": args.jobs, "mode": mode.label, "created": stamp,
        },
        "suites": {s.name: {"title": s.title, "dataset": s.dataset, "count": s.count, "support": s.support.label,
                            "metric": s.metric} for s in suite_list},
        "results": cells,
    }
    (out / "results.json").write_text(json.dumps(document, indent=1))
    plots.suite_chart(cells, suite_list, out / "chart.png")
    print(f"\nwrote {out / 'results.json'} and {out / 'chart.png'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
