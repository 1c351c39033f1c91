"""feature_score: the weighted sum of the scale-free placement terms kernels.FEATURES, best first.

Each term is a ratio of like quantities (ring cells, H, L, W, the box's own sides), so one weight
vector serves a 10 x 10 bin, an 80 x 45 container and a 587 x 233 truck alike. The weights
(DEFAULT_WEIGHTS) were chosen by training/tune_policy.py on tuning seeds and generated instances
only; its record is training/tuned/feature_score.json.

Where it is cheap (L x W x orientations <= cells_below, e.g. a 10 x 10 bin) every anchor is
searched, elsewhere the seed's corner points (with the every-cell fallback before a new container
opens, as for WallE). A flow of new boxes (ShipmentState.repetition below NEW_FLOW: cut pieces, mixed
parcels) is searched at every anchor up to cells_new (a 120 x 80 pallet), which packed those better on
the tuning seeds. The planners rank with `planning()`, which keeps the points beyond cells_below: they
rank hundreds of times a decision. Containers fill in order: any candidate in an earlier container
outranks every candidate in a later one. Ties: lower x, then y, then the earlier orientation.

What a placement leaves for later boxes (RERANK_TERMS): the kernel's best `rerank` candidates are
re-scored with the gaps above the box and to the far walls that no row of the sides seen so far can
fill, weighed by how much the flow repeats itself (ShipmentState.repetition: 0 while every box is new,
so mixed parcels and cut pieces are ranked as before; near 1 for a few SKUs, where a stack of 39 cm
boxes under a 220 cm roof wastes 25 cm a column and a stack of 24 cm ones 4 cm).
"""

from __future__ import annotations

import dataclasses
import itertools
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from service.engine import Box, ContainerSpec, Placement, ShipmentState, kernels

from .base import rank_candidates

DEFAULT_WEIGHTS: dict[str, float] = {
    "g_var": 0.2847,
    "g_high": -0.1382,
    "g_flush": 0.1858,
    "z": -0.395,
    "top": 0.3331,
    "x": -0.2431,
    "y": -0.2928,
    "void": -0.3166,
    "contact": 0.4899,
    "support": 0.3101,
    "dz": 0.1098,
    "upright": -0.0616,
    "across": -0.0368,
    "dead_top": 1.0,
    "dead_side": 2.0,
}
"""Weight per kernels.FEATURES name (missing names weigh 0), as training/tuned/feature_score.json
records them: low resting levels, side contact with walls and neighbours, a level bottom, little
trapped void, the near end and side of the container first (walls build along its length), boxes
lying rather than standing on end. (g_var weighs positive: with contact in the score, a box sunk into
a pit scores well.) The search started from the previous weights (those without the two orientation
terms); a second search from these found nothing better in 14 generations. dead_top and dead_side
(RERANK_TERMS) came later, by a grid over both with the other weights fixed (training/tuned/
feature_score_dead.json and feature_score_dead_1000.json, two tuning seeds): see docs/history.md."""


NEW_FLOW = 0.5
"""ShipmentState.repetition below which a flow counts as new boxes (cells_new): cut pieces and mixed parcels
stay near 0, a flow of a few SKUs passes it within its first boxes."""

REPEATED_OFFSETS: dict[str, float] = {"g_var": 0.3}
"""Added to the weights (per kernels.FEATURES name) in proportion to ShipmentState.repetition cubed
(REPEATED_POWER), for a box at most 1/REPEATED_SMALL of the container's volume. A flow of a few SKUs of
small boxes (BR's 3 to 20 box types in a truck; repetition near 1 after its first boxes) is packed with
a steeper ring-difference term (g_var: a box set into a step of its neighbours' height, where a row of
its own kind will continue). RS's 125 box kinds (repetition about 0.3 mid-episode, 0.03 once cubed) and
new flows keep the weights as they were, and so do boxes a few of which fill a container, where whole
multiples of the box tile it. Chosen on tuning seeds 1000 / 2000 / 3000 only (generated BR-like, RS,
imm-like and imm-tiling instances; records training/tuned/feature_score_repeated_1000.json and _2000;
docs/history.md, stop 29): BR-like with 3 and 5 types +1.1 to +2.5 points at every seed, the BR-like
mix +0.1 to +0.9, RS, imm-like and imm-tiling within their noise. With across -0.3 as well (the first
choice, from the 3- and 5-type sets alone) the tuning objective was 0.05 lower over the two seeds.
Applied linearly (power 1) and ungated, such offsets cost RS corners up to 3.7 points and imm-like up to
4 containers in 30 problems; without the size gate, imm-tiling lost 6 / 14 / 6 containers."""
REPEATED_POWER = 3
"""The power of ShipmentState.repetition that weighs REPEATED_OFFSETS (above)."""
REPEATED_SMALL = 30
"""REPEATED_OFFSETS act on a box whose volume is at most the container's / this (above). Tuning seeds,
measured with the first choice of offsets (g_var and across): at 30 every BR-like gain stayed and
imm-tiling went 359 / 435 / 409 -> 354 / 421 / 405 containers (without the offsets 353 / 421 / 403); at
100 BR-like lost up to a point of the gain."""

CAPACITY_FLOW = 0.5
"""ShipmentState.repetition from which `capacity` re-orders a large box's candidates (the kinds seen then
foretell the next boxes). thpack9-like flows pass it within their first boxes, RS once its 35 kinds (by
sorted sides) repeat; cut pieces and mixed parcels stay near 0."""

RERANK_TERMS = (
    "dead_top",  # (g - best[g]) / H, g = H - (z + dz): the gap above the box that no stack of the sides seen can fill
    "dead_side",  # the same for the gaps to the far walls, (gx - best[gx]) / L + (gy - best[gy]) / W
)
"""Terms about what a placement leaves for later boxes, weighed after the kernel's ranking (see rank):
best is ShipmentState.reach, the longest row of the sides seen so far (every placed box's and this one's)
that a gap holds. A gap no such row fills is space later boxes like these cannot use: with a few box
kinds, the stack heights and row lengths that add up to the container's sides."""


@dataclass
class FeatureScore:
    weights: dict[str, float] = field(default_factory=lambda: dict(DEFAULT_WEIGHTS))
    """Weight per kernels.FEATURES or RERANK_TERMS name; missing names weigh 0."""
    repeated: dict[str, float] = field(default_factory=lambda: dict(REPEATED_OFFSETS))
    """Per kernels.FEATURES name, added to the weight in proportion to repetition ** REPEATED_POWER
    (REPEATED_OFFSETS); {}: the weights alone, whatever the flow."""
    rerank: int = 10
    """How many of the kernel's best candidates the RERANK_TERMS re-order (when one of them weighs)."""
    cells_below: int = 2048
    """Search every cell when L x W x orientations is at most this (a 10 x 10 bin: 600 anchors), else
    the seed's points; 0: always the points."""
    cells_new: int = 60000
    """For a flow of new boxes (repetition below NEW_FLOW) every anchor is searched up to this many
    (L x W x orientations: an 80 x 45 container 21600, a 120 x 80 pallet 57600, a 587 x 233 truck 820 k);
    0: cells_below alone. Tuning seeds, online, points -> every cell: parcels 20 episodes at seeds 1000 /
    2000 / 3000 47.7 / 48.4 / 47.4 -> 49.5 / 50.0 / 48.8 % (validation 48.3 -> 49.6), weighted parcels 10
    at seed 1000 37.3 -> 38.7, cut 10 at seeds 1000 / 2000 13.0 / 13.0 containers either way (containers
    - 1 + the last one's fill 12.28 / 12.27 -> 12.19 / 12.23). For repeated boxes the points build more
    regular layers: imm-like 30 problems at seed 1000, every cell whatever the flow: 655 -> 661
    containers. Not in planners (planning()): a pick from 10 on cut took 62 against 16 ms and packed worse
    (12.2 against 12.0 containers, 6 episodes), on parcels 152 against 4.4 ms (50.8 against 51.4 %)."""
    capacity: int = 8
    """How many of the best candidates in the first container holding the box are re-ordered by what the
    container then still takes (module docstring), for a box of more than 1/REPEATED_SMALL of its container
    in a flow of repetition CAPACITY_FLOW or more; 0: never. Tuning seeds, online, thpack9-like flows (30
    problems), containers without -> with (8): imm-like 655 -> 644 (seed 1000), 721 -> 682 (2000);
    imm-tiling 352 -> 344, 420 -> 421. Each box of the fill counted at its full volume, whatever its kind's
    share: 649, 683, 345, 417 (and a container that a few rare small boxes fill looked as good as one that
    holds two more of the common big ones); 16 candidates: 655 and 346 at seed 1000; the largest kind
    first: 660 and 342. Cut pieces and mixed parcels never pass its gate, nor BR's small boxes in a truck."""
    in_order: bool = True
    """Containers fill in order (any candidate in an earlier one first); False: the score alone decides."""
    name: str = field(default="feature_score", init=False)
    comparable_scores: ClassVar[bool] = True
    """Its scores are weighted sums of scale-free ratios, so the scores of two boxes compare (a buffer pick
    by regret, planners.REGRET_BUFFER, weighs one box's against another's)."""

    def __post_init__(self) -> None:
        unknown = set(self.weights) - set(kernels.FEATURES) - set(RERANK_TERMS)
        if unknown:
            known = ", ".join((*kernels.FEATURES, *RERANK_TERMS))
            raise ValueError(f"unknown features {sorted(unknown)}; known: {known}")
        unknown = set(self.repeated) - set(kernels.FEATURES)
        if unknown:
            raise ValueError(f"unknown repeated-flow features {sorted(unknown)}; known: {', '.join(kernels.FEATURES)}")
        if self.rerank < 1:
            raise ValueError("rerank must be >= 1")
        if not all(np.isfinite(v) for v in (*self.weights.values(), *self.repeated.values())):
            raise ValueError("weights must be finite")
        self._weights = np.zeros(kernels.N_FEATURES, dtype=np.float64)
        for name, value in self.weights.items():
            if name in kernels.FEATURES:
                self._weights[kernels.FEATURES.index(name)] = value
        self._repeated = np.zeros(kernels.N_FEATURES, dtype=np.float64)
        for name, value in self.repeated.items():
            self._repeated[kernels.FEATURES.index(name)] = value
        self._any_repeated = bool(self._repeated.any())
        self._dead_top = float(self.weights.get("dead_top", 0.0))
        self._dead_side = float(self.weights.get("dead_side", 0.0))
        if self.capacity < 0:
            raise ValueError("capacity must be >= 0")
        self._plain: FeatureScore | None = None

    @property
    def score_weights(self) -> tuple[float, ...]:
        """One weight per kernels.FEATURES entry, in order (without the repeated-flow offsets: weights_for)."""
        return tuple(float(w) for w in self._weights)

    def weights_for(self, repetition: float, container: ContainerSpec, box: Box) -> np.ndarray:
        """The kernel's weights for `box` in a flow that repeats itself this much: the weights plus
        repetition ** REPEATED_POWER times the repeated-flow offsets, where the box is small beside the
        container (REPEATED_SMALL)."""
        if repetition <= 0.0 or not self._any_repeated or container.volume < REPEATED_SMALL * box.volume:
            return self._weights
        return self._weights + repetition**REPEATED_POWER * self._repeated

    def search_for(self, container: ContainerSpec, n_orientations: int, repetition: float = 1.0) -> str:
        """"cells" where every anchor is cheap to score (or, for a flow of new boxes, cheap enough), else
        "points"."""
        anchors = container.cells * n_orientations
        if anchors <= self.cells_below or (repetition < NEW_FLOW and anchors <= self.cells_new):
            return "cells"
        return "points"

    def searches(self, state: ShipmentState, box: Box) -> str:
        """How `rank` searches for `box` in `state`: "cells" or "points" (search_for); the planners compare
        it with their planning view's."""
        ext, _ = state.fitting_extents(box)
        return self.search_for(state.container, len(ext), state.repetition)

    def planning(self) -> FeatureScore:
        """The ranking the planners use: the same, but the points beyond cells_below (cells_new = 0) and no
        capacity re-ordering (their roll-outs and picks rank hundreds of times a decision)."""
        return dataclasses.replace(self, cells_new=0, capacity=0) if self.cells_new or self.capacity else self

    def choose(self, state: ShipmentState, box: Box) -> Placement | None:
        ranked = self.rank(state, box, 1)
        return ranked[0] if ranked else None

    def rank(self, state: ShipmentState, box: Box, k: int) -> list[Placement]:
        """The k best feasible placements, best first: `ranked` (below), then where the flow repeats and
        the box is large, its first container's candidates by what the container still takes (capacity)."""
        small = state.uniform and state.container.volume >= REPEATED_SMALL * box.volume  # (types: per container)
        if not self.capacity or state.repetition < CAPACITY_FLOW or small:
            return self.ranked(state, box, k)
        ranked = self.ranked(state, box, max(k, self.capacity))
        if len(ranked) < 2:
            return ranked[:k]
        c = ranked[0].container
        if state.spec_for(c, box).volume >= REPEATED_SMALL * box.volume:  # the repeated offsets act there instead
            return ranked[:k]
        same = list(itertools.takewhile(lambda p: p.container == c, ranked[: self.capacity]))
        if len(same) < 2:
            return ranked[:k]
        plain = self.plain()
        kinds = sorted(state.box_counts, key=lambda kind: -state.box_counts[kind])  # stable: first seen first
        if box not in state.box_counts:
            kinds.append(box)
        alone = state.alone(c, box)
        # a kind seen in a container of another type may not fit this one's (too tall, too heavy): it
        # takes no room here, and asking the policy to place it would be refused
        kinds = [kind for kind in kinds if alone.container.holds(kind)]
        most = max(state.box_counts.values(), default=1)
        shares = [state.box_counts.get(kind, 1) / most for kind in kinds]
        takes = [_takes(plain, alone.copy(), p, box, kinds, shares) for p in same]
        order = sorted(range(len(same)), key=lambda t: -takes[t])  # stable: ties keep the ranking
        return ([same[t] for t in order] + ranked[len(same) :])[:k]

    def plain(self) -> FeatureScore:
        """This policy without the capacity re-ordering: what fills a container in the capacity test."""
        if self._plain is None:
            self._plain = dataclasses.replace(self, capacity=0)
        return self._plain

    def ranked(self, state: ShipmentState, box: Box, k: int) -> list[Placement]:
        """The k best feasible placements by the weighted features, best first.

        With RERANK_TERMS weighed, the kernel ranks max(k, rerank) candidates by the kernel features and
        their scores gain the RERANK_TERMS; they are re-ordered by the same key as the kernel's (the
        earlier container first when in_order, then the score; ties keep the kernel's order)."""
        ext, _ = state.fitting_extents(box)
        # the sides seen predict the next boxes only as far as the flow repeats itself: with no box
        # repeated so far the terms weigh nothing and the kernel's ranking stands
        repetition = state.repetition
        dead = repetition > 0.0 and (self._dead_top != 0.0 or self._dead_side != 0.0)
        search = self.search_for(state.container, len(ext), repetition)
        weights = self.weights_for(repetition, state.container, box)
        if not dead:
            return rank_candidates(state, box, k, scorer=kernels.SCORE_FEATURES, weights=weights,
                                   in_order=self.in_order, search=search)
        # re-scored in the kernel on the raw top-k (kernels.rescore_dead_gaps); the first k of the
        # re-ordering come from the earliest containers holding k candidates, so the scan may stop there
        # (enough=k) however many it ranks for the re-ordering
        gaps = (state.reach(box), self._dead_top * repetition, self._dead_side * repetition)
        return rank_candidates(
            state, box, max(k, self.rerank), scorer=kernels.SCORE_FEATURES, weights=weights,
            in_order=self.in_order, search=search, enough=k, dead_gaps=gaps,
        )


def _takes(
    policy: FeatureScore, one: ShipmentState, p: Placement, box: Box, kinds: list[Box], shares: list[float]
) -> float:
    """The box volume a container still takes after `box` is placed at `p`: `one` (the container alone,
    ShipmentState.alone: changed) filled by `policy` with one of `kinds` at a time, the first of them that
    still fits each time, until none does; each box's volume weighed by its kind's share (its count over
    the most frequent kind's), since a kind seen rarely will not come often enough to fill what is left."""
    one.place(dataclasses.replace(p, container=0), box)
    volume = 0.0
    placed = True
    while placed:
        placed = False
        for kind, share in zip(kinds, shares, strict=True):
            q = policy.choose(one, kind)
            if q is not None:
                one.place(q, kind)
                volume += share * q.volume
                placed = True
                break
    return volume
