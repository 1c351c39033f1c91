"""What the learners share: the CleanRL-style command line, seeding, a time / step budget, the run
folder with its CSV log and learning-curve PNG, and the served form of a position agent.

A learner's `Args` dataclass (one line of doc per field) becomes its command line (`parse_args`);
`minutes` and `steps` bound a run, whichever comes first, so the documented defaults (about 30 min on
this 2-core CPU) and the short runs that were actually made are the same code with other numbers.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import random
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import torch

from service.engine import Box, InvalidInput, Placement, ShipmentState
from training import plots
from training.anchors import REFERENCE, target_container
from training.datasets import Episode, br_like_episodes
from training.env import PositionRules, decode_position, position_observation, resolve_cell
from training.seeds import (
    TRAIN_DATASETS,
    TRAIN_SEED_MIN,
    TUNING_SEED,
    VAL_SEED,
    SeedOverlap,
    check_training_seeds,
    episode_at,
)

A = TypeVar("A")


def parse_args(cls: type[A], argv: Sequence[str] | None, prog: str, description: str) -> A:
    """The dataclass `cls`'s fields as --flags (bools as --x / --no-x), their defaults as defaults."""
    parser = argparse.ArgumentParser(prog=prog, description=description)
    for f in dataclasses.fields(cls):  # type: ignore[arg-type]
        default = f.default
        flag = "--" + f.name.replace("_", "-")
        if isinstance(default, bool):
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, default=default)
        elif isinstance(default, tuple):
            parser.add_argument(flag, type=int, nargs="+", default=list(default))
        else:
            parser.add_argument(flag, type=type(default), default=default)
    values = vars(parser.parse_args(argv))
    for f in dataclasses.fields(cls):  # type: ignore[arg-type]
        if isinstance(f.default, tuple):
            values[f.name] = tuple(values[f.name])
    return cls(**values)


def seed_everything(seed: int, threads: int = 1) -> np.random.Generator:
    """The one seeding block: python, numpy, torch (and torch's thread count); returns a numpy RNG."""
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)
    torch.set_num_threads(threads)
    return np.random.default_rng(seed)


@dataclass
class Budget:
    """Stop at `steps` steps or `minutes` of wall time, whichever comes first (0: no limit)."""

    minutes: float
    steps: int
    started: float = field(default_factory=time.perf_counter)

    def over(self, step: int) -> bool:
        if self.steps and step >= self.steps:
            return True
        return bool(self.minutes) and self.elapsed > 60 * self.minutes

    @property
    def elapsed(self) -> float:
        return time.perf_counter() - self.started


def run_folder(out: str, name: str) -> Path:
    """--out, or runs/<name>-<UTC time>; created."""
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
    folder = Path(out) if out else Path("runs") / f"{name}-{stamp}"
    folder.mkdir(parents=True, exist_ok=True)
    return folder


class CsvLog:
    """log.csv of a run: one dict per row, columns from the first row, flushed as written."""

    def __init__(self, path: Path):
        self.path = path
        self.rows: list[dict[str, Any]] = []
        self._file = path.open("w", newline="")
        self._writer: csv.DictWriter[str] | None = None

    def write(self, row: Mapping[str, Any]) -> None:
        if self._writer is None:
            self._writer = csv.DictWriter(self._file, fieldnames=list(row))
            self._writer.writeheader()
        self._writer.writerow(dict(row))
        self._file.flush()
        self.rows.append(dict(row))

    def close(self) -> None:
        self._file.close()


def curve_png(
    rows: Sequence[Mapping[str, Any]], x: str, series: Sequence[tuple[str, str]], path: Path, title: str, ylabel: str
) -> None:
    """A learning curve: each (column, label) of `series` against column `x` (rows without it skipped),
    with a rolling mean where there are many points."""
    plt = plots.pyplot()
    fig, ax = plt.subplots(figsize=(8, 4.2))
    for column, label in series:
        pts = [(float(r[x]), float(r[column])) for r in rows if r.get(column) not in (None, "")]
        if not pts:
            continue
        xs, ys = np.array(pts).T
        window = max(1, min(25, len(ys) // 8))
        line = ax.plot(xs, ys, ".", alpha=0.3 if window > 1 else 1.0, markersize=3)[0]
        if window > 1:
            kernel = np.ones(window) / window
            ax.plot(xs[window - 1 :], np.convolve(ys, kernel, "valid"), color=line.get_color(),
                    label=f"{label} (rolling {window})")
        else:
            line.set_label(label)
            line.set_linestyle("-")
    ax.set_xlabel(x)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_json(path: Path, value: Any) -> None:
    path.write_text(json.dumps(value, indent=1, default=str))


LEARNER_DATASETS = (*TRAIN_DATASETS, "br-like")
"""Datasets a learner trains on: training.seeds' own, and the generated BR-like instances (587 x 233 x 220,
never the OR-Library files) for the learners that must work on the BR container."""


def learner_episode(dataset: str, seed: int) -> Episode:
    """Episode 0 of `dataset` at dataset seed `seed`: training.seeds.episode_at for its datasets (which
    refuses seeds below TRAIN_SEED_MIN), the same rule here for "br-like", whose tuning seed
    (training.seeds.TUNING_SEED) is refused too."""
    if dataset in TRAIN_DATASETS:
        return episode_at(dataset, seed)
    if dataset != "br-like":
        raise ValueError(f"learner dataset must be one of {LEARNER_DATASETS}, got {dataset!r}")
    if seed < TRAIN_SEED_MIN or seed == TUNING_SEED:
        raise SeedOverlap(f"br-like seeds must be >= {TRAIN_SEED_MIN} and not the tuning seed {TUNING_SEED}: {seed}")
    return next(br_like_episodes(1, seed))


def learner_episodes(dataset: str, base_seed: int, count: int) -> list[Episode]:
    """Training episodes at dataset seeds base_seed .. base_seed + count - 1, which must stay inside the
    training range (training.seeds.check_training_seeds: below the demonstration and validation seeds)."""
    if base_seed < TRAIN_SEED_MIN:
        raise SeedOverlap(f"training seeds must be >= {TRAIN_SEED_MIN} (evaluation uses lower ones), got {base_seed}")
    check_training_seeds(base_seed, count, 0)
    if base_seed <= TUNING_SEED < base_seed + count:
        raise SeedOverlap(f"training seeds {base_seed}..{base_seed + count - 1} would include the tuning seed")
    return [learner_episode(dataset, base_seed + i) for i in range(count)]


def learner_validation(dataset: str, count: int) -> list[Episode]:
    """Validation episodes (model selection, never the evaluation set): dataset seeds VAL_SEED + i."""
    return [learner_episode(dataset, VAL_SEED + i) for i in range(count)]


# -- a position agent, served ------------------------------------------------------------------------


@dataclass
class Tally:
    """What a served learner did: decisions, first tries that were feasible as given, corrections."""

    decisions: int = 0
    """Boxes the policy was asked about that had a target container."""
    tries: int = 0
    """Cells proposed (first tries and retries)."""
    feasible_first: int = 0
    """Decisions whose first proposed cell was feasible as given."""
    feasible_tries: int = 0
    """Proposed cells that were feasible as given."""
    snapped: int = 0
    """Decisions placed by the heuristic correction."""
    fallback: int = 0
    """Decisions placed by the fallback heuristic (the seed's "let the heuristic search")."""
    discarded: int = 0
    """Decisions that ended with the box discarded (None)."""

    def add(self, other: Tally) -> None:
        for f in dataclasses.fields(self):
            setattr(self, f.name, getattr(self, f.name) + getattr(other, f.name))

    def rates(self) -> dict[str, float | None]:
        d, t = self.decisions, self.tries
        return {
            "feasible_first_rate": self.feasible_first / d if d else None,
            "feasible_try_rate": self.feasible_tries / t if t else None,
            "snapped_rate": self.snapped / d if d else None,
            "fallback_rate": self.fallback / d if d else None,
            "discarded_rate": self.discarded / d if d else None,
        }


Actor = Callable[[np.ndarray, bool], np.ndarray]
"""obs -> action in [-1, 1]^3; the flag asks for an exploratory (sampled / noisy) action instead of the mean."""


@dataclass
class PositionPolicy:
    """A position agent behind `Policy.choose`: the agent gives (i, j) and an orientation in the target
    container (training.anchors.target_container); PositionRules say what an infeasible cell costs:
    snap to the best anchor within +-snap cells, then ask again (an exploratory action) up to `retries`
    tries or discard the box (None: the evaluation counts it unplaced). With `fallback` a box that is
    still without a cell goes where the reference WallE puts it (the seed's behavioural-cloning
    correction: "let the heuristic search for a position in the search space")."""

    actor: Actor
    rules: PositionRules
    name: str = "position"
    fallback: bool = False
    observe: Callable[[ShipmentState, int, Box], np.ndarray] = position_observation
    """The actor's input for (state, target container, box): training.env.position_observation by default."""
    tally: Tally = field(default_factory=Tally)

    def choose(self, state: ShipmentState, box: Box) -> Placement | None:
        c = target_container(state, box)  # InvalidInput for a box larger than the container, as policies do
        if c is None:
            return None
        self.tally.decisions += 1
        obs = self.observe(state, c, box)
        tries = self.rules.retries if self.rules.infeasible == "retry" else 1
        for t in range(tries):
            o, x, y = decode_position(self.actor(obs, t > 0), state, box)
            p, snapped = resolve_cell(state, c, box, o, x, y, self.rules.snap)
            self.tally.tries += 1
            if p is not None and not snapped:
                self.tally.feasible_tries += 1
                self.tally.feasible_first += t == 0
            if p is not None:
                self.tally.snapped += snapped
                return p
        return self.give_up(state, box)

    def give_up(self, state: ShipmentState, box: Box) -> Placement | None:
        """No cell of the agent's was taken: the fallback heuristic's choice, or discard the box."""
        if self.fallback:
            p = REFERENCE.choose(state, box)
            if p is not None:
                self.tally.fallback += 1
                return p
        self.tally.discarded += 1
        return None


def play(policy: Any, episode: Episode, support: Any) -> ShipmentState:
    """Run a policy over one episode as training.evaluate does (skip a None, stop where the episode says)."""
    state = ShipmentState(episode.container, episode.max_containers, support)
    for box in episode.boxes:
        try:
            p = policy.choose(state, box)
        except InvalidInput:
            p = None
        if p is None:
            if episode.stop_at_first_unplaced:
                break
            continue
        state.place(p)
    return state


def mean_fill(policy: Any, episodes: Sequence[Episode], support: Any = "corners") -> float:
    """The policy's mean fill over the episodes, each played by `play` (one policy object throughout)."""
    return float(np.mean([play(policy, ep, support).fill for ep in episodes]))


def served_validation(policy: Any, episodes: Sequence[Episode]) -> dict[str, Any]:
    """A validation row of a served learner: val_fill (mean_fill) and its tally's rates as val_<rate>."""
    return {"val_fill": mean_fill(policy, episodes), **{f"val_{k}": v for k, v in policy.tally.rates().items()}}
