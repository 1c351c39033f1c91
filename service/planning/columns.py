"""Column generation: the mix of kinds in each container as a cutting-stock problem (Gilmore & Gomory).

A free order of a few kinds in many copies over many containers of one type (thpack9's Ivancic
problems) asks how many containers of each *pattern* (boxes of each kind one container holds) cover
the order. patterns.py answers it greedily, container after container with a pilot; here it is
solved as a whole:
- Columns: patterns, each with its fill (a guillotine layout, guillotine.py, realised through the
  engine in an empty container with at most the copies the order has). The first columns: the layout
  of the most volume over every kind, each kind alone and, over two kinds, every kind but one (on the
  imm-like tuning problems, 30 each: 574 / 605 containers without the last, 572 / 605 with them).
- The linear relaxation: min sum x_p subject to sum_p a_kp x_p >= n_k (n_k: the copies of kind k),
  x >= 0 (HiGHS, through scipy). Its duals price the kinds: what one more box of kind k costs in
  containers.
- Pricing: the guillotine layout of the most priced value (each kind at its dual, plus a trace of its
  volume so that kinds priced 0 still fill what room is left), realised as above. Where it is worth
  more than one container and is a new pattern it joins the columns, and the relaxation is solved
  again; at most ROUNDS times, or until the deadline.
- The integer problem over the columns (scipy's milp, within the time left; where it finds no solution
  in time, the relaxation rounded up).
- The plan: the chosen patterns, most volume first, each stamped x_p times into fresh containers; a
  container is realised with the copies left, so a pattern used where fewer copies remain is realised
  in part (skipping what would then hang). What no container holds after that is left to the caller
  (the free planner places it with the policy, largest first).
Covering rather than partitioning (>= n_k) lets a pattern be used where the last copies of a kind run
short; the realisation drops what is missing.
"""

from __future__ import annotations

import dataclasses
import importlib
import math
import time
from collections.abc import Sequence
from types import ModuleType
from typing import Any

import numpy as np

from service.engine import Box, Placement, ShipmentState

from . import guillotine
from .blocks import copies_by_kind

ROUNDS = 30
"""Pricing rounds at most. Without a deadline, thpack9's 47 problems stop after 0 to 10 rounds (1.2 on
average) and 30 imm-like ones after 0 to 8: no new layout is worth more than one container at the
relaxation's prices."""

VOLUME_TRACE = 1e-6
"""Each box's value in the pricing layout gains this times its share of the container's volume: a tie
breaker among layouts of equal price that keeps kinds priced 0 in the room left."""

_optimize: ModuleType | None = None
"""scipy.optimize, imported by load() on first use: it adds about 37 MiB to a process, which a service
that never plans such an order need not carry."""


def load() -> float:
    """Import scipy.optimize if not yet done; the seconds it took (0 after the first call), which the
    free planner leaves out of an order's budget so that the first order is planned as the next ones."""
    global _optimize
    if _optimize is not None:
        return 0.0
    t0 = time.perf_counter()
    _optimize = importlib.import_module("scipy.optimize")
    return time.perf_counter() - t0


def _scipy() -> Any:
    load()
    return _optimize


Layout = list[tuple[int, int, int, int, int, int, int, str]]
"""guillotine.layout's boxes: (kind, x, y, z, dx, dy, dz, orientation name)."""


@dataclasses.dataclass(frozen=True)
class Result:
    steps: list[tuple[int, Placement]]
    """(index into boxes, placement) in loading order."""
    left: list[int]
    """Indices of the boxes no container of the patterns holds, largest first (the caller places them)."""
    state: ShipmentState
    """A copy of the state with the steps applied."""
    columns: int
    """Patterns generated."""
    relaxation: float
    """The relaxation's optimum over the last columns (a lower bound on the containers these columns
    need, not on the order's)."""


class _Columns:
    def __init__(self, state: ShipmentState, kinds: list[Box], demand: list[int], deadline: float):
        self.kinds = kinds
        self.demand = demand
        self.empty = ShipmentState(state.container, 1, state.support)
        self.spec = state.container
        self.orientations = guillotine.orientations(kinds, self.spec)
        self.deadline = deadline
        self.offered: list[Box] = [k for k, n in zip(kinds, demand, strict=True) for _ in range(n)]
        self.kind_of = [j for j, n in enumerate(demand) for _ in range(n)]
        self.patterns: dict[tuple[int, ...], Layout] = {}
        """Each pattern (copies of each kind) with the layout that realises it."""

    def realise(self, layout: Layout, left: Sequence[int]) -> list[tuple[int, Placement]]:
        """The layout in the empty container with at most `left` copies of each kind: (kind, placement)."""
        copies, start = [], 0
        for n, m in zip(self.demand, left, strict=True):
            copies.append(list(range(start, start + m)))
            start += n
        steps = guillotine.realise(self.empty, layout, copies, self.offered)
        return [(self.kind_of[i], p) for i, p in steps]

    def add(self, values: Sequence[float] | None, only: set[int] | None = None) -> tuple[int, ...] | None:
        """The layout of the most value (volume where `values` is None) over the kinds in `only` (all by
        default) as a column; the new pattern, or None where the layout gives none or one already known."""
        orientations = [o for o in self.orientations if only is None or o[0] in only]
        found = guillotine.layout(self.spec.length, self.spec.width, self.spec.height, orientations,
                                  self.deadline, values)
        if not found:
            return None
        counts = [0] * len(self.kinds)
        for kind, _ in self.realise(found, self.demand):
            counts[kind] += 1
        pattern = tuple(counts)
        if not any(pattern) or pattern in self.patterns:
            return None
        self.patterns[pattern] = found
        return pattern

    def _matrix(self) -> tuple[np.ndarray, np.ndarray]:
        """(kinds x columns copies, the copies of each kind the order has), as floats."""
        return np.array(list(self.patterns), dtype=np.float64).T, np.array(self.demand, dtype=np.float64)

    def _linear(self, a: np.ndarray, demand: np.ndarray) -> Any:
        """scipy's result of the linear relaxation min sum x, a x >= demand, x >= 0."""
        return _scipy().linprog(np.ones(a.shape[1]), A_ub=-a, b_ub=-demand, bounds=(0, None), method="highs")

    def relaxation(self) -> tuple[float, np.ndarray]:
        """The linear relaxation over the columns: (its optimum, the dual price of each kind)."""
        res = self._linear(*self._matrix())
        if res.status != 0:
            raise _Infeasible
        return float(res.fun), np.maximum(-np.asarray(res.ineqlin.marginals), 0.0)

    def integer(self) -> list[int]:
        """How many containers of each pattern (in the columns' order): the integer optimum over the
        columns, or the relaxation rounded up where milp finds none in the time left."""
        a, demand = self._matrix()
        left = max(0.05, self.deadline - time.perf_counter())
        opt = _scipy()
        res = opt.milp(np.ones(a.shape[1]), constraints=opt.LinearConstraint(a, lb=demand, ub=np.inf),
                       integrality=np.ones(a.shape[1]), bounds=opt.Bounds(0, np.inf), options={"time_limit": left})
        if res.x is not None:
            return [round(float(v)) for v in res.x]
        return [math.ceil(v - 1e-9) for v in self._linear(a, demand).x]


class _Infeasible(Exception):
    """The columns cannot cover the order (some kind is in no pattern)."""


def build(state: ShipmentState, boxes: Sequence[Box], deadline: float) -> Result | None:
    """The boxes in the patterns of the integer solution (module docstring), in fresh containers after the
    open ones of a copy of `state` (one container type); None where the columns cannot cover the order
    (a kind fits no empty container alone) or no layout is made before `deadline` (time.perf_counter())."""
    copies = copies_by_kind(boxes)
    kinds = list(copies)
    demand = [len(copies[k]) for k in kinds]
    cols = _Columns(state, kinds, demand, deadline)
    cols.add(None)
    for k in range(len(kinds)):
        cols.add(None, {k})
        if len(kinds) > 2:
            cols.add(None, set(range(len(kinds))) - {k})
    if not cols.patterns:
        return None
    try:
        bound, duals = cols.relaxation()
        share = [VOLUME_TRACE * k.volume / state.container.volume for k in kinds]
        for _ in range(ROUNDS):
            if time.perf_counter() > deadline:
                break
            values = [float(d) + t for d, t in zip(duals, share, strict=True)]
            pattern = cols.add(values)
            if pattern is None or float(np.dot(duals, pattern)) <= 1.0 + 1e-9:
                break  # no new column prices above one container: the relaxation is optimal over layouts
            bound, duals = cols.relaxation()
    except _Infeasible:
        return None
    uses = cols.integer()
    chosen = sorted(
        ((p, n) for p, n in zip(cols.patterns, uses, strict=True) if n > 0),
        key=lambda pn: -sum(c * k.volume for c, k in zip(pn[0], kinds, strict=True)),
    )
    # stamp the patterns, each container realised with the copies left
    trial = state.copy()
    placed: list[tuple[int, Placement]] = []
    left = list(demand)
    for pattern, times in chosen:
        for _ in range(times):
            if not any(left) or not trial.can_open:
                break
            steps = cols.realise(cols.patterns[pattern], left)
            if not steps:
                continue
            c = trial.n_open
            for kind, p in steps:
                i = copies[kinds[kind]].pop()
                q = dataclasses.replace(p, container=c)
                trial.place(q, boxes[i])
                placed.append((i, q))
                left[kind] -= 1
    # what the patterns left (a short last copy of a pattern, or a kind crowded out), largest first
    left_over = sorted((i for queue in copies.values() for i in queue), key=lambda i: (-boxes[i].volume, i))
    return Result(placed, left_over, trial, len(cols.patterns), bound)
