"""Towers: kind-pure stacks for a flow of a few kinds of box into one container, whatever their order.

Why. A truck loaded online from a random sequence of a few SKUs (BR's 3 to 20 box types) cannot follow
a plan whose blocks stand on blocks of other kinds: the kind underneath may come last. forecast's block
plan (forecast.py) therefore ends far below the same plan given the whole order in any sequence (BR-like
trucks of the tuning seeds: online 73.9 %, free orders about 90). A tower holds one kind in one
orientation, stacked from the floor, so whichever box comes next has a place ready on its own kind: a
stack's next level is always supported, every corner on the box below it, under every support rule.

How (`choose`):
- a stack: the top of a box of the same kind whose top nothing covers (its footprint all at its top
  level), where one more fits under the roof, the lowest such top first, then the earliest placed;
- else a new tower on the free top of a closed tower of another kind (one whose own kind has no level
  left under the roof), the footprint within that top (`_on_closed_top`);
- else one at a closed tower's top level reaching beyond that top, over tops no higher and covering no
  open tower's top (`_across_closed_tops`): two closed towers side by side at one level take a box
  wider than either;
- else a new tower on free floor: each orientation that fits, where the footprint's back or front meets
  a wall or a side of a box on the floor along x, and its left or right side does so along y; the
  most value first, then the lowest x, then y. The value: the share of
  the footprint's perimeter that touches walls or occupied floor (the touching-perimeter rule of 2D bin
  packing, Lodi, Martello & Vigo 1999) plus the share of the container's height a full stack of that
  orientation fills, or (stop 41) the copies of the kind still to come where they fill less
  (`_kind_share`);
- else nothing: the caller decides (forecast's plan, then its base).
Each is checked by ShipmentState.check, so every rule (payload, max_load) is the engine's.

When (`applies`): one container of one type, every box of known kind, at least FIRST_DECISIONS
placements, and a flow that repeats, judged in one of two ways:
- the kinds estimate: after MIN_REPEATS repeated kinds, the number of kinds K estimated from those seen
  (the distinct count of n draws from K equally likely kinds, K (1 - exp(-n / K)), solved for one kind
  more than seen), against how many boxes of their mean volume the container holds, must leave COPIES
  boxes a kind. Once it has admitted a flow, it stays admitted: new kinds arriving later made the
  estimate shut and open again (a 20-kind BR-like truck: four times over its first 27 boxes), the
  boxes in between standing where the caller put them. Solved for the kinds seen alone, chance repeats
  among a flow's first boxes let RS flows in: 3 of 100 upright episodes of seed 3000 (70 points lost
  between them); with one kind more, none of 600 RS episodes at seeds 2000 and 3000 (none, corners,
  upright) lost;
- in a container that holds MANY_BOXES boxes or more (`_many_boxes`), from the first repeat, unless the
  distinct count is implausibly high for a flow of as many kinds as leave COPIES boxes a kind
  (`_plausible_distinct`): many-kind trucks, whose estimate opens late, come in from their first
  boxes, a flow of parcels of random sizes (which repeat by chance) does not;
- provisionally (stop 41), before either has judged: from the third box to the tenth, in a
  container that holds LARGEST_BOXES boxes of the largest volume seen (`PROVISIONAL_DECISIONS`).
PCT's RS flow (about 37 boxes to a 10^3 bin, of 125 kinds) stays out; BR's trucks (100 to 500 boxes of
3 to 20 kinds) come in after a few boxes. Before that the caller decides, so the first boxes stand where
its ranking puts them, and a tower grows on any of them that has a free top. A given order (the whole
list known in its sequence) is decided so too, box by box (forecast.py).

Measured (BR-like trucks of the tuning seeds 1000 / 2000, 20 each, online fill %, through forecast):
- a new tower's order: the lowest x first, then height use, then y: 75.27 / 77.05; the touching
  perimeter first, then x, height use, y: 76.53 / 78.68; with the end wall as a corner (first form:
  +0.37 / +0.23); perimeter share plus w times the height use, w = 0.25 / 0.5 / 1 / 2: 78.24 / 79.27,
  78.68 / 79.69, 78.38 / 79.80, 78.49 / 79.98 (kept: 1, in its final form 78.57 / 79.78; seed 3000:
  79.11, the plan alone 73.87);
- the highest free top first instead of the lowest: 75.30 / 77.06 against 75.27 / 77.05;
- a new tower on a closed tower's top before free floor: 78.57 / 79.78 -> 79.28 / 80.37 (seed 3000:
  79.11 -> 79.01); on any free top of another kind, open or closed: 66.40 / 64.89;
- a new tower also just before the near side of each box on the floor (x - dx, y - dy): 79.28 / 80.37
  / 79.01 -> 79.71 / 81.08 / 80.39 (seeds 1000 / 2000 / 3000; kept). With it, the height use weighed
  0.5 or 2 against the perimeter share: 79.19 / 81.23, 79.53 / 81.35; FIRST_DECISIONS 3: 79.80 / 81.34
  / 80.39 (RS unchanged; not kept, within noise). RS (30 episodes, seeds 2000 / 3000) with all of it:
  corners 77.01 / 75.10, none 82.50 / 82.71, upright (seed 2000) 55.29, each as without towers or
  better (none at seed 2000: 82.09 without).
Stop 40 (BR-like fill % at seeds 1000 / 2000 / 3000 / 4000 / 5000, 20 trucks each; stop 39's towers
79.31 / 80.99 / 80.67 / 80.41 / 79.25):
- across closed tops before free floor: 79.55 / 81.17 / 80.24 (after free floor instead: no change);
- with it, the kinds estimate kept once it admits: 79.91 / 81.17 / 80.31;
- with both, MANY_BOXES' route, the mean plus 2 standard errors: 80.61 / 81.48 / 80.36 / 80.88 / 79.81;
  with 3 (MEAN_ERRORS, kept): 80.61 / 81.70 / 79.99 / 80.59 / 79.66, +0.38 on the mean of the five
  seeds. RS, 100 episodes a setting: as with the route shut at seeds 2000 and 4000; at 3000 none 83.01
  (82.95 shut), corners 75.89 (76.03), upright 54.98 (54.98). Parcels of random sizes into one pallet
  or one truck (30 episodes, seed 5000, with 2 errors): 65.03 / 63.95, as with the first step.
- the route's forms tried (RS: 30 episodes at seed 2000): from the first box (the ratio to the mean
  volume seen, no repeat needed): 81.24 / 82.43 / 80.24, but parcels on one pallet 65.03 -> 63.72 and
  RS corners 77.01 -> 74.19; from the first repeat, the ratio to the plain mean: RS corners 74.19; to
  the mean plus two standard errors, from the third box: one RS episode in, corners 75.55 (from the
  fifth: as shut); 1 or 3 deviations, 2 or 6 copies in `_plausible_distinct`: BR-like the same to the
  hundredth;
- a penalty for the strips a footprint leaves beside it that no sum of the kinds' sides fills (0.25 /
  0.5 / 1 / 2 times the waste's area per footprint area): 79.19 / 80.77, 78.71 / 80.75, 78.53 / 80.61,
  77.54 / 79.63 against 79.31 / 80.99 (not kept);
- a new tower by the lowest y first, then x: 80.36 / 81.33 / 80.73 / 81.32 / 79.50 against the kept
  80.61 / 81.70 / 79.99 / 80.59 / 79.66 (not kept: two seeds up, three down);
- a closed top of another kind before the box's own stack, where the column would fill 95 % of the
  height or more: 80.50 / 81.58 / 80.66 against 80.61 / 81.48 / 80.36 (not kept).
Stop 41 (BR-like fill % at seeds 1000 to 10000, 20 trucks each; stop 40's towers 80.61 / 81.70 /
79.99 / 80.59 / 79.66 / 81.23 / 80.99 / 79.31 / 80.72 / 81.16, mean 80.60):
- a new floor tower's height use counted over the copies of its kind still to come (`_kind_share`):
  80.91 / 81.46 / 80.22 / 80.72 / 79.78 / 81.29 / 81.29 / 79.40 / 80.73 / 81.26, mean 80.71 (nine
  seeds of ten up or level). The flow taken as 0.8 or 1.2 container volumes: 80.56 / 80.70; the kinds
  by the estimate instead of those seen: 80.66; every column of the kind averaged, not only where
  they fill less than one: 80.08 (five seeds); the share also on closed tops: 80.70;
- with it, the provisional route: 80.78 / 81.52 / 80.62 / 81.39 / 80.17 / 81.09 / 81.84 / 79.41 /
  80.69 / 81.09, mean 80.86; 20-kind trucks (seeds 1000 to 5000) 77.94 -> 77.97. Its forms (seeds
  1000 to 5000, 80.62 without; RS corners at seed 3000, 76.01 without): the plain mean volume seen,
  boxes 2 to 5, 81.43, RS corners 72.56; the mean plus 3 standard errors, boxes 4 to 5, 80.88, 75.58;
  the largest box, 64 of them, boxes 2 to 10, 81.62, 74.81 (upright 54.98 -> 53.99); 128 of them,
  boxes 2 to 10, 81.07, 76.23, but at seed 2000 corners 76.63 -> 75.33; boxes 3 to 10 (kept), 80.89,
  RS as without to within 0.25 at seeds 2000 and 3000. (The first box is the caller's in any form: no
  kind seen yet, `one_known_flow`.) Parcels of random
  sizes into one pallet or one truck (seed 5000, 20 episodes): 65.08 / 63.90 without, 65.16 / 63.86;
- other kinds' boxes on the open top of a kind whose copies to come are spent (the estimate at 1 or
  less, or the kinds estimated and none left): 20-kind trucks 77.94 -> 77.45 / 77.44 (not kept).
Tried and not kept (stop 39): a penalty for the strip a footprint leaves beside it narrower than any kind's
narrowest side (counted per side, 0.25: 76.09 / 78.37; by area, 0.5: 78.27 / 80.05, against 78.57 /
79.78); no corner against the far wall (79.19 / 80.44, but 78.38 against 79.11 at seed 3000); a box of
another kind with the same footprint on a free top (75.24 / 76.94 against 75.27 / 77.05); in a pick
(planners.pick), stacks before new towers (buffer of 10, seed 1000: 80.59 -> 80.70).

Deterministic: a function of the state's placements and their boxes alone, like every policy here.
"""

from __future__ import annotations

import math
import threading
import weakref

import numpy as np

from service.engine import Box, Placement, ShipmentState

FIRST_DECISIONS = 5
"""Placements before the flow is judged (`applies`). Towers from the very first box (a prototype that
put every first box of a kind on the floor) packed BR-like trucks best, but PCT's RS flows with corners
fell 77.0 -> 69.6 % (30 episodes, seed 2000): the gate needs some boxes to judge by. With an earlier
version of the value (the touching perimeter first), BR-like fill % at seeds 1000 / 2000: 3 placements
76.90 / 78.37, 5 76.53 / 78.68, 8 77.20 / 77.60."""
MIN_REPEATS = 2
"""Boxes of a kind seen before, at least, before the flow is judged: one early repeat in PCT's RS flow
(125 kinds) would estimate a few kinds."""
MANY_BOXES = 64.0
"""A container this many boxes large (of the boxes' mean volume, taken from above: `_many_boxes`) lets
towers in from the first repeat after FIRST_DECISIONS placements, before the kinds can be estimated
(`applies`). Many-kind trucks waited for the estimate, which opens late and shut again while new kinds
kept coming (a 20-kind BR-like truck: open and shut four times over its first 27 boxes); their first
boxes stood where feature_score put them. PCT's RS bin holds about 37 of its boxes, a BR truck 100 to
200."""
MEAN_ERRORS = 3.0
"""Standard errors added to the mean volume seen where MANY_BOXES is judged (`_many_boxes`). RS flows
(100 episodes of each setting, tuning seed 3000, against the route shut: none 82.95, corners 76.03,
upright 54.98): with 2, 82.87 / 75.52 / 54.72; with 3, 83.01 / 75.89 / 54.98 (seeds 2000 and 4000: as
shut). BR-like fill % at seeds 1000 to 5000: 80.61 / 81.48 / 80.36 / 80.88 / 79.81 with 2, 80.61 /
81.70 / 79.99 / 80.59 / 79.66 with 3 (kept); from the eighth placement instead of the fifth, with 2:
79.94 / 81.19 / 80.29 / 80.50 / 79.80, RS at seed 3000 83.04 / 75.94 / 54.98."""
PROVISIONAL_FIRST = 2
PROVISIONAL_DECISIONS = 10
"""The provisional route (`applies`): after PROVISIONAL_FIRST placements and before PROVISIONAL_DECISIONS
(boxes 3 to 10), while the gates above cannot admit, towers serve a flow into a container that holds
LARGEST_BOXES boxes of the largest volume seen, repeat or not. A many-kind truck's first boxes, which
the gate cannot judge yet, stood where feature_score put them, often on end (a 111 x 97 x 42 box 111
high, one to a column), and the truck's floor was laid around them: towers from the second box on (the
first is the caller's: no kind seen yet) packed BR-like trucks of the tuning seeds 1000 to 5000 at
81.20 / 82.94 / 82.02 / 82.51 / 81.95 against 80.91 / 81.46 / 80.22 / 80.72 / 79.78. Judged by the
largest box, not the mean (PCT's RS bin holds 37 of its mean box, but 1000 of a 1 x 1 x 1), and from
the third box: RS, 100 episodes each at seeds 2000 / 3000 (none, corners, upright), as without the
route to within 0.25 (from the second box, 128 largest boxes: corners 76.63 -> 75.33 at seed 2000)."""
LARGEST_BOXES = 128.0
"""Boxes of the largest volume seen the container must hold for the provisional route: 2 MANY_BOXES.
BR's truck holds 128 boxes of 235 000 cm^3 (a 75 x 60 x 52 box); a pallet (120 x 80 x 150) of 11 250."""
PLAUSIBLE_SIGMAS = 2.0
"""How far (in standard deviations) the distinct count may lie above what MANY_BOXES' route expects of
a flow of container / mean volume / COPIES kinds (`_plausible_distinct`) before it shuts: a flow of
parcels of random sizes, which repeat now and then by chance, never has so few kinds."""
COPIES = 3.0
"""The least boxes a kind the container must hold for towers (`applies`). Measured with MIN_REPEATS
(BR-like fill % at seeds 1000 / 2000, 20 trucks each; RS 30 episodes, corners at seeds 2000 / 3000 and
none at 2000, against 77.01 / 75.10 / 82.09 without towers): 4 copies and 1 repeat 76.53 / 78.68, RS
77.41 / 74.93 / 82.26; 3 and 2: 77.01 / 79.28, RS 77.01 / 75.10 / 82.50; 2 and 2: 77.17 / 79.28, RS
76.43 / 75.10 / 82.50; 3 and 3: 76.55 / 78.28 (same earlier value as FIRST_DECISIONS)."""


def estimated_kinds(seen: int, distinct: int) -> float:
    """K with K (1 - exp(-seen / K)) = distinct: how many equally likely kinds a flow of `seen` boxes
    showing `distinct` kinds draws from (math.inf where no box repeated)."""
    if distinct >= seen:
        return math.inf
    lo, hi = float(distinct), float(distinct) * 2.0
    while hi * (1.0 - math.exp(-seen / hi)) < distinct:
        lo, hi = hi, hi * 2.0
    for _ in range(50):  # the left side grows with K: bisect to well under one kind
        mid = (lo + hi) / 2.0
        if mid * (1.0 - math.exp(-seen / mid)) < distinct:
            lo = mid
        else:
            hi = mid
    return hi


class _Index:
    """What `applies` and `choose` read of a state's placements, brought up to date from the placements
    added since (placements are only ever appended): without it each decision walked every placement,
    4.5 ms a decision late in a truck of 3000 small cartons."""

    def __init__(self) -> None:
        self.seen = 0
        """Placements taken in so far."""
        self.volume = 0
        """Their boxes' volume."""
        self.free: list[int] = []
        """Indices of the placements whose top nothing covers, in placement order."""
        self.xs, self.ys = {0}, {0}
        """The x and y ends of the boxes on the floor (and 0): corners a new tower is tried at."""
        self.starts_x: set[int] = set()
        self.starts_y: set[int] = set()
        """The x and y starts of the boxes on the floor: a new tower is also tried just before them."""
        self.counts: dict[Box, int] = {}
        """The placed boxes by kind, as ShipmentState.box_counts of the placements taken in."""
        self.estimated = False
        """Whether the kinds estimate admitted the flow after some placement so far (`applies`)."""

    def update(self, state: ShipmentState) -> _Index:
        placements, boxes = state.placements, state.boxes
        for j in range(self.seen, len(placements)):
            p = placements[j]
            b = boxes[j]
            self.volume += 0 if b is None else b.volume
            if b is not None:
                self.counts[b] = self.counts.get(b, 0) + 1
                n = j + 1
                # kept from the placements alone, so that a copy of the state decides the same
                self.estimated = self.estimated or _estimate_admits(state.container.volume, n, self.volume, self.counts)
            if p.z == 0:
                self.xs.add(p.x + p.dx)
                self.ys.add(p.y + p.dy)
                self.starts_x.add(p.x)
                self.starts_y.add(p.y)
            # a box covers every top under its footprint (it rests on the highest, above the rest)
            self.free = [i for i in self.free if not _overlap(placements[i], p)] + [j]
        self.seen = len(placements)
        return self


_INDEXES: weakref.WeakKeyDictionary[ShipmentState, _Index] = weakref.WeakKeyDictionary()
_INDEXES_LOCK = threading.Lock()


def _index(state: ShipmentState) -> _Index:
    with _INDEXES_LOCK:
        index = _INDEXES.get(state)
        if index is None or index.seen > len(state.placements):
            index = _INDEXES[state] = _Index()
        return index.update(state)


def _open(q: Placement, roof: int) -> bool:
    """Whether one more box of q's extents fits on q's top under the roof (a tower that may still grow;
    else closed)."""
    return q.z + 2 * q.dz <= roof


def _column_share(top: int, dz: int, roof: int) -> float:
    """The share of the container's height a column fills once boxes dz high are stacked from `top` to
    the roof: a tower's height use, on the floor (top 0) or on another tower's top."""
    return (top + (roof - top) // dz * dz) / roof


def _copies_to_come(state: ShipmentState, box: Box, index: _Index) -> float:
    """How many boxes of box's kind, this one included, the flow still brings, at least 1: a flow of one
    container's volume (the boxes' mean volume seen), its kinds seen in equal shares, less those of
    box's kind placed. BR's problems each hold 97 to 100 % of their container's volume."""
    if not index.counts:
        return math.inf
    share = _mean_fit(state, index) / len(index.counts)
    return max(1.0, share - index.counts.get(box, 0))


def _mean_fit(state: ShipmentState, index: _Index) -> float:
    """How many boxes of the mean volume placed the container holds (some box placed)."""
    return state.container.volume / (index.volume / len(state.boxes))


def _kind_share(dz: int, roof: int, copies: float) -> float:
    """The share of the container's height a new floor tower of boxes dz high fills with the copies still
    to come (`_copies_to_come`): a full stack's (`_column_share` on the floor) where they fill a column,
    else theirs alone. A kind of few copies then stands on a tall side: 6 boxes 30 high leave a column
    180 of 220 high, whose top no other kind takes while it is open; 73 high, two columns 219 high."""
    if copies >= roof // dz:
        return _column_share(0, dz, roof)
    return max(1, round(copies)) * dz / roof


def _overlap(a: Placement, b: Placement) -> bool:
    return a.x < b.x + b.dx and b.x < a.x + a.dx and a.y < b.y + b.dy and b.y < a.y + a.dy


def one_known_flow(state: ShipmentState) -> bool:
    """One container of one type, some boxes placed, every one of known kind: the flows towers and
    forecast's plan judge by the kinds seen."""
    if not state.uniform or state.max_containers != 1 or not state.box_counts:
        return False
    return sum(state.box_counts.values()) == len(state.boxes)  # else a box of unknown kind


def applies(state: ShipmentState, sample: bool = True) -> bool:
    """Whether the state's flow is one towers serve (module docstring). `sample`: whether the placed
    boxes came in the flow's order, so that the provisional route may judge by them; not in a pick from a
    buffer, which places the boxes it prefers first (their largest says nothing of the flow's)."""
    n = len(state.boxes)
    if not one_known_flow(state):
        return False
    index = _index(state)
    if n >= FIRST_DECISIONS and (index.estimated or _many_boxes_admit(state, index)):
        return True  # once the estimate admits, new kinds arriving later do not shut the towers again
    window = PROVISIONAL_FIRST <= n < PROVISIONAL_DECISIONS
    return sample and window and _largest_fit(state, index) >= LARGEST_BOXES


def _many_boxes_admit(state: ShipmentState, index: _Index) -> bool:
    """MANY_BOXES' route (module docstring): a repeat, a container of many boxes of the mean volume
    seen, and a plausible distinct count."""
    n = len(state.boxes)
    distinct = len(state.box_counts)
    if n - distinct < 1 or _many_boxes(state.container.volume, n, index.counts) < MANY_BOXES:
        return False
    kinds = _mean_fit(state, index) / COPIES  # the most kinds COPIES boxes each fill
    return distinct <= _plausible_distinct(n, kinds, PLAUSIBLE_SIGMAS)


def _largest_fit(state: ShipmentState, index: _Index) -> float:
    """How many boxes of the largest volume seen the container holds (the provisional route)."""
    return state.container.volume / max(b.volume for b in index.counts)


def _estimate_admits(volume: int, n: int, box_volume: int, counts: dict[Box, int]) -> bool:
    """The kinds estimate's test (module docstring): after FIRST_DECISIONS placements and MIN_REPEATS
    repeats, room for COPIES boxes of the mean volume for each kind of the estimate."""
    distinct = len(counts)
    if n < FIRST_DECISIONS or n - distinct < MIN_REPEATS:
        return False
    # one kind more than seen: the first boxes of a flow of many kinds repeat by chance now and then
    return volume / (box_volume / n) >= COPIES * estimated_kinds(n, distinct + 1)


def _many_boxes(volume: int, n: int, counts: dict[Box, int]) -> float:
    """How many boxes the container holds, of the mean volume seen plus MEAN_ERRORS standard errors: the
    first few boxes of a flow of boxes with sides 1..5 (PCT's RS) can be small by chance."""
    total = sum(c * b.volume for b, c in counts.items())
    squares = sum(c * b.volume * b.volume for b, c in counts.items())
    mean = total / n
    variance = max(0.0, (squares - n * mean * mean) / (n - 1)) if n > 1 else 0.0
    return volume / (mean + MEAN_ERRORS * math.sqrt(variance / n))


def _plausible_distinct(n: int, kinds: float, sigmas: float) -> float:
    """The most distinct kinds n draws from `kinds` equally likely ones plausibly show: the expected
    count plus `sigmas` standard deviations (occupancy: with q_m = (1 - m / K)^n, E = K (1 - q_1),
    Var = K (K - 1) q_2 + K q_1 - K^2 q_1^2); 0 where no kind is allowed."""
    if kinds < 1.0:
        return 0.0
    q1 = (1.0 - 1.0 / kinds) ** n
    q2 = (1.0 - 2.0 / kinds) ** n if kinds > 2.0 else 0.0
    expected = kinds * (1.0 - q1)
    variance = max(0.0, kinds * (kinds - 1.0) * q2 + kinds * q1 - kinds * kinds * q1 * q1)
    return expected + sigmas * math.sqrt(variance)


def choose(state: ShipmentState, box: Box, sample: bool = True) -> Placement | None:
    """The tower placement for `box` (module docstring), or None where there is none. `sample`: whether
    the placed boxes came in the flow's order, so that `_copies_to_come` may judge by them (not in a pick
    from a buffer, which places the boxes it prefers first: a full stack's height use there, as before
    stop 41; buffer of 3 on BR-like trucks of seeds 1000 to 5000, 80.84 so against 80.57)."""
    if state.n_open == 0:
        return None
    index = _index(state)
    roof = state.container.height
    best: tuple[tuple[int, int], Placement] | None = None
    for i in index.free:
        q = state.placements[i]
        top = q.z + q.dz
        if not _open(q, roof) or (best is not None and (top, i) >= best[0]) or state.boxes[i] != box:
            continue
        best = ((top, i), Placement(q.container, q.x, q.y, top, q.dx, q.dy, q.dz, q.orientation))
    if best is not None and state.check(best[1], box) is None:
        return best[1]
    closed = _on_closed_top(state, box, index.free)
    if closed is None:
        closed = _across_closed_tops(state, box, index.free)
    if closed is not None:
        return closed
    return _new_tower(state, box, state.heights[0], index, sample)


def _on_closed_top(state: ShipmentState, box: Box, free: list[int]) -> Placement | None:
    """A new tower on the free top of a closed tower of another kind (one whose own kind has no level
    left under the roof), at its back-left corner, the footprint within the top: the most value first
    (the share of the container's height the column would then fill plus the share of the top the
    footprint covers), then the lowest top, then the earliest placed; None where there is none."""
    roof = state.container.height
    exts, indices = box.fitting_extents(state.container)
    best: tuple[tuple[float, int, int], Placement] | None = None
    for i in free:
        q, b = state.placements[i], state.boxes[i]
        top = q.z + q.dz
        if b is None or _open(q, roof) or b == box:
            continue  # its own kind may still grow there
        for (dx, dy, dz), o in zip(exts.tolist(), indices.tolist(), strict=True):
            if dx > q.dx or dy > q.dy or top + dz > roof:
                continue
            value = _column_share(top, dz, roof) + dx * dy / (q.dx * q.dy)
            key = (-round(value, 2), top, i)
            if best is None or key < best[0]:
                best = (key, Placement(q.container, q.x, q.y, top, dx, dy, dz, box.orientations[o].name))
    if best is not None and state.check(best[1], box) is None:
        return best[1]
    return None


def _across_closed_tops(state: ShipmentState, box: Box, free: list[int]) -> Placement | None:
    """A new tower at the level of a closed tower's free top, its footprint at a corner of that top and
    reaching beyond it over tops no higher (level neighbours, or lower ones it bridges): nothing in its
    footprint above that level and no open tower's free top under it. The most value first (the share
    of the container's height the column would then fill plus the share of the footprint resting at
    that level), then the lowest level, the earliest placed, x, y; None where there is none. The engine's
    support rule (corners, full) decides in `check` whether the footprint rests well enough."""
    roof = state.container.height
    heights = state.heights[0]
    placements = state.placements
    open_tops = [placements[i] for i in free if _open(placements[i], roof)]
    exts, indices = box.fitting_extents(state.container)
    length, width = state.container.length, state.container.width
    best: tuple[tuple[float, int, int, int, int], Placement] | None = None
    for i in free:
        q = placements[i]
        top = q.z + q.dz
        if _open(q, roof):
            continue  # its own kind may still grow there
        for (dx, dy, dz), o in zip(exts.tolist(), indices.tolist(), strict=True):
            if top + dz > roof or (dx <= q.dx and dy <= q.dy):
                continue  # no room, or within the top (_on_closed_top's)
            for x in {q.x, q.x + q.dx - dx}:
                for y in {q.y, q.y + q.dy - dy}:
                    if x < 0 or y < 0 or x + dx > length or y + dy > width:
                        continue
                    under = heights[x : x + dx, y : y + dy]
                    if int(under.max()) != top:
                        continue
                    p = Placement(q.container, x, y, top, dx, dy, dz, box.orientations[o].name)
                    if any(_overlap(r, p) for r in open_tops):
                        continue
                    value = _column_share(top, dz, roof) + float((under == top).mean())
                    key = (-round(value, 2), top, i, x, y)
                    if (best is None or key < best[0]) and state.check(p, box) is None:
                        best = (key, p)
    return None if best is None else best[1]


def _new_tower(
    state: ShipmentState, box: Box, heights: np.ndarray, index: _Index, sample: bool = True
) -> Placement | None:
    """A new tower on free floor (module docstring), tried where a footprint's back or front, and its left
    or right side, meets a wall or the side of a box on the floor; None where no orientation's footprint
    is free anywhere there."""
    length, width, roof = state.container.length, state.container.width, state.container.height
    # occupied floor cells, summed: a rectangle's count is four lookups (_cells)
    occupied = np.zeros((length + 1, width + 1), dtype=np.int64)
    occupied[1:, 1:] = np.cumsum(np.cumsum(heights > 0, axis=0), axis=1)
    exts, indices = box.fitting_extents(state.container)
    copies = _copies_to_come(state, box, index) if sample else math.inf
    best: tuple[tuple[float, int, int], Placement] | None = None
    for ext, o in zip(exts.tolist(), indices.tolist(), strict=True):
        dx, dy, dz = ext
        xs = index.xs | {length - dx} | {x - dx for x in index.starts_x}
        ys = index.ys | {width - dy} | {y - dy for y in index.starts_y}
        xs_fit = np.array(sorted(x for x in xs if 0 <= x <= length - dx), dtype=np.int64)
        ys_fit = np.array(sorted(y for y in ys if 0 <= y <= width - dy), dtype=np.int64)
        if not len(xs_fit) or not len(ys_fit):
            continue
        gx, gy = (g.ravel() for g in np.meshgrid(xs_fit, ys_fit, indexing="ij"))
        free = _cells(occupied, gx, gy, gx + dx, gy + dy) == 0
        if not free.any():
            continue
        x, y = gx[free], gy[free]
        # the share of the perimeter touching, plus the share of the height a full stack fills (one
        # orientation's, the same at every position), to a hundredth so that near-equal ones go by x
        touch = _contact(occupied, x, y, dx, dy, length, width) / (2 * (dx + dy))
        value = np.round(touch + _kind_share(dz, roof, copies), 2)
        j = int(np.lexsort((y, x, -value))[0])
        key = (-float(value[j]), int(x[j]), int(y[j]))
        if best is None or key < best[0]:
            best = (key, Placement(0, int(x[j]), int(y[j]), 0, dx, dy, dz, box.orientations[o].name))
    if best is not None and state.check(best[1], box) is None:
        return best[1]
    return None


def _cells(occupied: np.ndarray, x0: np.ndarray, y0: np.ndarray, x1: np.ndarray, y1: np.ndarray) -> np.ndarray:
    """Occupied floor cells in each [x0, x1) x [y0, y1) (0 where it is empty)."""
    x1, y1 = np.maximum(x1, x0), np.maximum(y1, y0)
    return occupied[x1, y1] - occupied[x0, y1] - occupied[x1, y0] + occupied[x0, y0]


def _contact(
    occupied: np.ndarray, x: np.ndarray, y: np.ndarray, dx: int, dy: int, length: int, width: int
) -> np.ndarray:
    """How much of each footprint's edge (at x, y, dx x dy) touches a wall or occupied floor: the cells
    just outside each of its four sides."""
    back = np.where(x == 0, dy, _cells(occupied, np.maximum(x - 1, 0), y, x, y + dy))
    end = np.minimum(x + dx, length)
    front = np.where(x + dx == length, dy, _cells(occupied, end, y, np.minimum(end + 1, length), y + dy))
    left = np.where(y == 0, dx, _cells(occupied, x, np.maximum(y - 1, 0), x + dx, y))
    side = np.minimum(y + dy, width)
    right = np.where(y + dy == width, dx, _cells(occupied, x, side, x + dx, np.minimum(side + 1, width)))
    return back + front + left + right

