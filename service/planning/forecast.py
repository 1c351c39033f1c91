"""forecast: the default policy. feature_score for a flow of a few kinds of box into one container,
following a plan for the boxes it expects to come.

Why. Online, a truck loaded from a random sequence of a few SKUs (BR's 3 to 20 box types in a 587 x 233
x 220 container) ends about 69 % full with feature_score, although almost nothing is lost below the top
view (0.3 %): a quarter of the container stays empty above it, on floor patches that the first, smaller
boxes cut too narrow for the large ones that come later. Knowing the whole order, the block builder
(blocks.py) packs the same boxes to about 90 %. A flow of a few kinds predicts itself: the kinds seen so
far, in the proportions seen, are what the rest of the container will be filled with.

Towers first (towers.py, since stop 39). Where the flow repeats enough for kind-pure stacks, each box
goes on the free top of its own kind or into a new tower on free floor, ready whatever comes next; a
block plan's slot may wait for a kind that comes last. BR-like trucks of the tuning seeds (20 each,
online fill %), the plan alone -> towers first: 73.23 -> 79.31 (seed 1000), 73.88 -> 80.99 (2000), 73.87
-> 80.67 (3000); with stop 40's gate and spans over closed tops 80.61 / 81.70 / 79.99. What the towers
do not place (no free top of the kind, no free floor for it) goes on as below. Given orders too
(`given`): the plan for the rest of the list, knowing what comes when, gave BR-like trucks 76.73 % (seed
1000) and 76.07 (2000), towers first 79.48 and 80.71 (79.47 and 80.10 with the first form of towers,
which already beat the plan).

How. At the scheduled points (after WARM placements, then every EVERY placements), a plan is built from
the state then: the kinds placed so far, each in proportion to its count, as many as MARGIN of the
container's free volume, block by block and then what the blocks leave by feature_score (blocks.build,
each of PLAN_ORDERS; the one that places the most volume). A decision takes the first slot of the plan,
in its loading order, that is for a box of the same kind, that no placement since has taken, and that
is feasible now (ShipmentState.check: the engine's rules, so a slot whose support is not built yet
waits). Where the plan holds no slot of the box's kind any more (a kind it did not expect, or more of
one), a plan from the present state serves this decision alone; where no slot is ready, the base
(feature_score; PackMan's model where the shipment names "packman") decides. A planned slot's placement
has no score (null over HTTP): the plan chose it, no score did. Anything else (several containers,
container types, a new or mixed flow, a box of unknown kind) is the base's decision unchanged; so are
`rank` and the planners' view (`planning`). A given order's copy (`given`, planners.plan_given) plans
for the rest of the order's list instead of a forecast, piloted (GIVEN_PILOT), and stops planning at the
order's deadline. The planners ask `planned` first: a look-ahead
takes the ready slot of the box in hand, a pick the buffered box whose ready slot comes first in the
plan (planners.lookahead, planners.pick); what the plan does not decide they rank as the base does.

Deterministic: a decision is a function of the state's history (its placements and their boxes) alone.
The plan of a scheduled point is kept in a per-process memo and, where missing (another worker, a
restart), rebuilt from that prefix of the history, so every process answers alike.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections import Counter, OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

from service.engine import Box, Placement, ShipmentState
from service.policies import FeatureScore, Policy

from . import blocks, towers

WARM = 10
"""Placements before the first plan: enough to have seen most kinds of a few-SKU flow."""
EVERY = 8
"""Placements between two scheduled plans. BR-like trucks of the tuning seeds (20 each, fill %): every 4
placements 73.36, every 8 73.88, every 16 70.96 at seed 2000 (feature_score 71.29)."""
MARGIN = 0.9
"""The forecast's volume over the container's free volume. Above 1 the builder chooses which kinds to
leave out, and a whole kind of the flow finds no slot (3-type BR-like trucks: a third of the boxes)."""
REPEATED = 0.5
"""The least share of repeated boxes (1 - distinct kinds / boxes placed) for which the flow is forecast."""
REPEATED_COMING = 2 / 3
"""The least share of repeats in the rest of a given order (`Forecast.given`) that opens the gate however
few boxes repeat so far: about three copies a kind. At REPEATED (0.5) it opened for RS's given orders (200
boxes of about 96 kinds), where planning packs less: 30 episodes of seed 1000, 83.8 -> 83.2 % with corners,
87.5 -> 86.9 without support; at 2/3 RS stays at 83.8 and BR-like trucks gain as much (`Forecast.given`)."""
PLAN_ORDERS = ("level", "wall")
"""blocks.ANCHOR_ORDERS the plan is built with; the one that places the most volume is followed."""
PLAN_BOXES = 600
"""The most boxes a plan is made for: where the free volume would hold more of the flow's boxes, the plan
is for the next PLAN_BOXES of them (in the same proportions), a horizon rather than the whole container.
A plan costs about its box count. A truck of three kinds of small cartons (30 x 20 x 15, 25 x 25 x 20,
40 x 30 x 10 cm), 1000 arrivals: decision p99 585 ms uncapped, 123 ms at 600. 3000 arrivals: fill 91.4 %
at 600, 87.6 % at 300 (whose short plans run out and are remade from the present state: p99 1040 ms),
feature_score 86.1 %. Every BR problem's first plan holds at most 437 boxes (BR1), so BR is planned as
before."""
TOWER_RANK = -1
"""The place in the loading order a tower's placement (towers.py) takes where a planner compares the
plan's ready slots across boxes (planners.pick): before every slot of the plan."""
MEMO = 256
"""Plans kept per process (least recently used dropped)."""
GIVEN_PILOT = 4
"""Blocks a given order's plan tries at each step (blocks.build's pilot: each placed on a copy, the truck
finished without a pilot, the block after which it holds the most kept), where the plan is for at most
GIVEN_PILOT_BOXES boxes. A given order knows what is still to come and is one request, so its plans may
cost more than an online decision's. BR-like trucks of the tuning seeds (20 each), given orders through
planners.plan_given (`training.evaluate --mode order-given --dataset br-like`), fill %, without -> with:
74.8 -> 76.7 (seed 1000), 75.6 -> 76.0 (2000), 75.5 -> 75.6 (3000); 36 trucks better, 24 worse (sign test
p = 0.16); an order's median time 1.07 -> 2.17 s (seed 1000, two at a time on two cores). A pilot of 8:
75.5 at seed 1000, its slowest orders near the 8 s budget (3.4 s median). Measured first without the
look-ahead (each decision the plan's slot or the base's): 8 blocks, +1.47 / +1.37 / +1.74 at the three
seeds (38 better, 22 worse). Online plans (forecasts, not given) stay unpiloted: 8 blocks there gained
+0.36 / +0.21 / +0.73 (34 better, 25 worse, p = 0.30) for a decision p99 of about 280 against 70 ms."""
GIVEN_PILOT_BOXES = 300
"""The most boxes a given order's plan is piloted for (GIVEN_PILOT): a larger plan costs more than the
order's budget allows. Three kinds of small cartons in a truck, piloted over 8 blocks, a given order of
300 took 1.3 s, of 400 2.4 s, of 600 4.9 s (1.0 s unpiloted). BR's problems hold up to 476 boxes (BR1):
while more than 300 are still to come, their plans are not piloted."""


class Ranking(Policy, Protocol):
    """A base a forecast stands on: a policy with a ranking, a planning view and a search it can name
    (FeatureScore, PackMan)."""

    def rank(self, state: ShipmentState, box: Box, k: int) -> list[Placement]: ...

    def planning(self) -> Policy: ...

    def searches(self, state: ShipmentState, box: Box) -> str | None: ...


Slot = tuple[Box, Placement]
_Key = tuple[int, int, int, int, int, int, int]


def _key(p: Placement) -> _Key:
    return (p.container, p.x, p.y, p.z, p.dx, p.dy, p.dz)


@dataclass
class Forecast:
    base: Ranking = field(default_factory=FeatureScore)
    """The ranking, the planners' view, and every decision the plan does not make: feature_score (policy
    "forecast"), or PackMan (policy "packman", PolicySet)."""
    builder: FeatureScore = field(default_factory=FeatureScore)
    """What fills the gaps the blocks leave in a plan (its planning view): a plan is the same whatever the
    base decides elsewhere."""
    warm: int = WARM
    every: int = EVERY
    margin: float = MARGIN
    name: str = field(default="forecast")
    """The policy name it serves as: "forecast", or the base's name where it serves as that policy."""
    order: tuple[Box, ...] | None = None
    """A given order's boxes, in their listed sequence, where this copy serves that order alone (`given`):
    its plans are for the boxes of the order still to come, not for a forecast of them."""
    deadline: float | None = None
    """A given order's time budget, as a time.perf_counter() value (`given`): from then on this copy plans
    no more and its base decides, as the order's look-ahead stops (planners.ORDER_GIVEN_SECONDS)."""

    @property
    def comparable_scores(self) -> bool:
        """Its scores are the base's (a planned slot has none)."""
        return bool(getattr(self.base, "comparable_scores", False))

    def __post_init__(self) -> None:
        if self.warm < 1 or self.every < 1:
            raise ValueError("warm and every must be >= 1")
        if not self.margin > 0.0:  # also refuses NaN
            raise ValueError("margin must be > 0")
        self._memo: OrderedDict[tuple[object, ...], tuple[Slot, ...]] = OrderedDict()
        self._lock = threading.Lock()
        self._offered = 0  # a given order's box in hand: order[_offered] (offer)
        # a given order's repeats, worked out once: kinds_from[i] = the distinct kinds in order[i:] (the
        # gate asks at every decision, and a set over the rest each time would cost the square of the order)
        self._kinds_from: list[int] = []
        if self.order is not None:
            seen: set[Box] = set()
            for b in reversed(self.order):
                seen.add(b)
                self._kinds_from.append(len(seen))
            self._kinds_from.reverse()

    def given(self, order: Sequence[Box], deadline: float | None = None) -> Forecast:
        """A copy for one order whose boxes arrive in the listed sequence (planners.plan_given), with a
        memo of its own: where it plans, the plan is for the rest of `order` (the box in hand, `offer`,
        and every box after it) instead of the kinds seen so far in their proportions, piloted where it is
        for at most GIVEN_PILOT_BOXES boxes (GIVEN_PILOT). The gate also opens where that rest repeats
        (REPEATED_COMING). Past `deadline` (a time.perf_counter() value) it plans no more: a truck of 2000
        small cartons took 37.6 s with a plan every EVERY placements to the end, against the order's 8 s.

        Why: BR-like trucks of the tuning seeds (20 each), given orders, fill %: 73.64 -> 74.79 (seed
        1000) and 73.70 -> 75.62 (seed 2000); with the gate of the boxes placed alone 74.00 / 74.88; the
        first plan after 20 placements instead of WARM (rest gate at 0.5) 74.32 / 75.50, after 1 placement
        73.44 (seed 1000; every 4: 73.60)."""
        return dataclasses.replace(self, order=tuple(order), deadline=deadline)

    def offer(self, index: int) -> None:
        """The box in hand is order[index] (a copy made by `given`; plan_given tells it before each
        decision)."""
        self._offered = index

    def _coming(self) -> tuple[Box, ...] | None:
        """The boxes of a given order still to come, the box in hand first; None without an order."""
        return None if self.order is None else self.order[self._offered :]

    # -- what feature_score does -------------------------------------------------------------------

    def rank(self, state: ShipmentState, box: Box, k: int) -> list[Placement]:
        return self.base.rank(state, box, k)

    def planning(self) -> Policy:
        return self.base.planning()

    def searches(self, state: ShipmentState, box: Box) -> str | None:
        return self.base.searches(state, box)

    # -- the forecast ------------------------------------------------------------------------------

    def choose(self, state: ShipmentState, box: Box) -> Placement | None:
        placed = self.follows(state, box)
        return placed if placed is not None else self.base.choose(state, box)

    def follows(self, state: ShipmentState, box: Box) -> Placement | None:
        """The plan's slot for `box` (module docstring), or None where the base decides."""
        slot = self.planned(state, box)
        return None if slot is None else slot[1]

    def planned(
        self, state: ShipmentState, box: Box, one_off: bool = True, sample: bool = True
    ) -> tuple[int, Placement] | None:
        """(its place in the plan's loading order, the slot) for `box`, or None where the plan has no
        ready slot of its kind. `one_off`: where the scheduled plan holds no untaken slot of the kind, a
        plan from the present state is made for this decision (follows); without it only the scheduled
        plan's slots count (a planner asking for each box of a buffer: its positions compare across boxes).
        `sample`: whether the placed boxes came in the flow's order (not in a pick from a buffer), so that
        towers may judge the flow by them (towers.applies' provisional route, towers.choose's copies)."""
        if self._past_deadline():
            return None  # a given order past its budget: the base decides the rest
        if towers.applies(state, sample):
            stacked = towers.choose(state, box, sample)
            if stacked is not None:
                return TOWER_RANK, stacked  # towers come before the plan (towers.py)
        n = len(state.placements)
        if not self._forecasts(state) or n < self.warm:
            return None
        at = self.warm + (n - self.warm) // self.every * self.every  # the last scheduled point
        slots = self._plan(state, at)
        taken = {_key(p) for p in state.placements[at:]}
        free = [(i, p) for i, (kind, p) in enumerate(slots) if kind == box and _key(p) not in taken]
        if not free and one_off:
            free = [(i, p) for i, (kind, p) in enumerate(self._plan(state, n, box)) if kind == box]
        for i, p in free:
            if state.check(p, box) is None:
                # the plan chose it, no score did (a gap fill's score was feature_score's in the plan's state)
                return i, (p if p.score is None else dataclasses.replace(p, score=None))
        return None

    def _past_deadline(self) -> bool:
        return self.deadline is not None and time.perf_counter() >= self.deadline

    def _forecasts(self, state: ShipmentState) -> bool:
        """Whether the state's flow is one this policy forecasts: one container of one type, every box of
        known kind, and at least REPEATED of them repeats."""
        if not towers.one_known_flow(state):
            return False
        n = len(state.boxes)
        i, order = self._offered, self.order
        if order is not None and i < len(order) and 1.0 - self._kinds_from[i] / (len(order) - i) >= REPEATED_COMING:
            return True  # a given order whose rest repeats: known, not forecast
        return 1.0 - len(state.box_counts) / n >= REPEATED

    def _plan(self, state: ShipmentState, at: int, box: Box | None = None) -> tuple[Slot, ...]:
        """The plan made from the first `at` placements, counting `box` among the kinds seen where given
        (memoised per process)."""
        key = (state.container, int(state.support), tuple(state.placements[:at]), tuple(state.boxes[:at]), box)
        with self._lock:
            found = self._memo.get(key)
            if found is not None:
                self._memo.move_to_end(key)
                return found
        prefix = state if at == len(state.placements) else _replayed(state, at)
        plan = self._build(prefix, box)
        with self._lock:
            self._memo[key] = plan
            while len(self._memo) > MEMO:
                self._memo.popitem(last=False)
        return plan

    def _build(self, state: ShipmentState, box: Box | None) -> tuple[Slot, ...]:
        coming = self._coming()
        boxes = forecast_boxes(state, self.margin, box) if coming is None else list(coming[:PLAN_BOXES])
        if not boxes:
            return ()
        best: tuple[int, tuple[Slot, ...]] | None = None
        view = self.builder.planning()
        pilot = GIVEN_PILOT if coming is not None and len(boxes) <= GIVEN_PILOT_BOXES else 0
        for order in PLAN_ORDERS:
            steps, _, after = blocks.build(view, state, boxes, order, blocks.BLOCK_SCORES[0][1], pilot=pilot)
            volume = int(after.packed_volume.sum())
            if best is None or volume > best[0]:
                best = (volume, tuple((boxes[i], p) for i, p in steps))
        assert best is not None
        return best[1]


def forecast_boxes(state: ShipmentState, margin: float = MARGIN, box: Box | None = None) -> list[Box]:
    """The boxes the rest of the flow is expected to bring: each kind placed so far (and `box`, where
    given) in proportion to its count, margin x the free volume of the open container in all, at most
    PLAN_BOXES of them (the kinds in the order first seen)."""
    counts = Counter(state.box_counts)
    if box is not None:
        counts[box] += 1
    seen = sum(b.volume * n for b, n in counts.items())
    free = state.container.volume * max(state.n_open, 1) - int(state.packed_volume.sum())
    if not seen or free <= 0:
        return []
    scale = margin * free / seen
    many = sum(counts.values())
    if many * scale > PLAN_BOXES:
        scale = PLAN_BOXES / many  # the next PLAN_BOXES boxes' worth, in the same proportions
    out: list[Box] = []
    for b, n in counts.items():
        out.extend([b] * round(n * scale))
    return out


def _replayed(state: ShipmentState, at: int) -> ShipmentState:
    """A fresh state holding the first `at` placements of `state`."""
    prefix = ShipmentState(state.container, state.max_containers, state.support, state.types, state.sequence)
    for p, b in zip(state.placements[:at], state.boxes[:at], strict=True):
        assert b is not None  # _forecasts
        prefix.place(p, b)
    return prefix
