"""The evaluation suites: what `python -m training.evaluate` runs, and the README's table.

Each suite is a dataset, an episode count, a support rule and the figure reported for it:
- "ratio": containers used per optimal container (cut, whose optimum is known), lower is better;
- "fill": placed volume / (containers used x container volume), in %, higher is better;
- "containers": the total count of containers used over the suite's problems, lower is better.

Reported suites use evaluation seed 0 and the OR-Library files; tuning (training/tune_policy.py) and
training use only seeds >= training.seeds.TRAIN_SEED_MIN and generated instances, never these.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from service.engine import Support

from .datasets import Episode, episodes
from .seeds import EVAL_SEED

Metric = Literal["ratio", "fill", "containers"]


@dataclass(frozen=True)
class Suite:
    name: str
    """Key in tables and JSON."""
    title: str
    """Column header."""
    dataset: str
    """training.datasets.episodes name."""
    count: int
    """Episodes, or the thpack file's problems."""
    support: Support
    metric: Metric

    def episodes(self, seed: int = EVAL_SEED, count: int | None = None) -> list[Episode]:
        return list(episodes(self.dataset, count or self.count, seed))


SUITES: tuple[Suite, ...] = (
    Suite("cut", "cut ratio", "cut", 20, Support.CORNERS, "ratio"),
    Suite("rs_none", "RS none %", "rs", 100, Support.NONE, "fill"),
    Suite("rs_corners", "RS corners %", "rs", 100, Support.CORNERS, "fill"),
    Suite("rs_upright", "RS upright %", "rs-upright", 100, Support.CORNERS, "fill"),
    *(Suite(f"br{n}", f"BR{n} %", f"br{n}", 100, Support.CORNERS, "fill") for n in range(1, 8)),
    Suite("parcels", "parcels %", "parcels", 20, Support.CORNERS, "fill"),
    Suite("parcels_weighted", "weighted parcels %", "parcels-weighted", 20, Support.CORNERS, "fill"),
    Suite("imm", "IMM total", "imm", 47, Support.CORNERS, "containers"),
)
"""Every reported suite, in table order. RS: PCT's setting (one 10^3 bin, sides 1..5, the episode
ends at the first box that fits nowhere), 6 rotations with support none and corners, and kept
upright (height vertical) with corners. BR: all 100 problems of thpack1..7, one 587 x 233 x 220
container, boxes in a seeded random order, a box that fits nowhere is rejected and the next one
comes. IMM: thpack9's 47 problems, each with its container type, total containers used. parcels:
mixed parcels on 120 x 80 x 150 pallets, 30 % of them this side up; weighted parcels: the same parcels
with weights, a 150 kg payload per pallet, max_loads and 15 % of them fragile
(training.datasets.weighted_parcel_episodes)."""

SUITE_NAMES = tuple(s.name for s in SUITES)


def suite(name: str) -> Suite:
    for s in SUITES:
        if s.name == name:
            return s
    raise ValueError(f"unknown suite {name!r}; known: {', '.join(SUITE_NAMES)}")
