"""The planners. Pure functions: each reads (state, policy, boxes), rolls out on copies, returns a choice.

Criteria, where the issue leaves them open (measured with `python -m training.evaluate --mode ...`):
- The planners rank with the policy's planning view where it has one (`planning()`: feature_score's keeps
  the seed's points where a decision made alone searches every cell, FeatureScore.cells_new; PackMan's
  ranks its candidates so): a planner ranks hundreds of times a decision. A look-ahead with nothing
  upcoming and a pick from one box are the policy's own decision, and a look-ahead ranks the box in hand
  by the policy itself (below).
- A roll-out places boxes one by one with `policy.choose` on a copy of the state, skipping a box that
  fits nowhere. Its value is (placed volume, fewer open containers, the sum of the policy's scores of
  the placements made, 0 where a policy gives none), compared in that order; ties keep the candidate
  the policy ranked first.
- A policy that follows a plan for the rest of the flow (forecast, and PackMan as served; `planned`)
  has its ready slot taken first: the look-ahead's box in hand takes its slot, a pick takes the buffered
  box whose ready slot comes first in the plan's loading order (only the scheduled plan's slots, whose
  places compare across boxes). The plan foresees more than a list of 5 or a buffer of 10. Tuning seeds
  (BR-like, 20 trucks, seed 1000, fill %; feature_score -> forecast): online 70.8 -> 73.2, look-ahead 5
  72.7 -> 73.6, buffer 3 72.5 -> 73.6, buffer 10 73.7 -> 74.4. What the plan does not decide is planned
  as below.
- Look-ahead: the policy's top LOOKAHEAD_K placements of the box in hand (LOOKAHEAD_WIDE_K in the last
  container where it is small, LOOKAHEAD_WIDE_CELLS), ranked by the policy itself
  (every cell where its own decision searches so), each followed by a roll-out of at most
  LOOKAHEAD_DEPTH upcoming boxes with the planning view. Where the view searches differently from the
  decision (`searches()`: feature_score's points against every cell, for a flow of new boxes), the
  roll-outs compare placed volume and open containers alone, ties to the policy's first candidate:
  their scores come from the coarser search. With no upcoming box it is the policy's own choice.
  Tuning seeds (feature_score, look-ahead 5, seed 1000; candidates and roll-outs by the view -> as
  here): parcels 10 episodes 47.3 -> 50.2 % (online 50.1: the look-ahead had packed 2.8 points worse
  than none), cut 10 episodes 13.0 containers either way, containers - 1 + the last one's fill 12.25
  -> 12.21 (online 12.19); RS and BR-like unchanged (their view searches as the decision does). With
  the candidates by the policy but the scores kept: parcels 49.0, cut 12.22; with the scores dropped
  everywhere: RS corners / none / upright 81.4 / 87.6 / 65.8 -> 79.6 / 86.2 / 60.2 % (60 episodes),
  BR-like 72.3 -> 69.5 (8).
- Pick: each buffered box's best placement by the policy; preferred: an earlier container, then the
  lowest resting level z, then the larger box, then the policy's score. The best PICK_ROLLOUTS of
  those are each followed by a roll-out of the other buffered boxes and the upcoming ones (at most
  LOOKAHEAD_DEPTH boxes); the best roll-out wins, ties to the preferred one. In a small container
  (DEEP_PICK_CELLS) every buffered box is rolled out so, over all the others. A wide buffer (at least
  REGRET_BUFFER boxes; not in a flow over several containers whose boxes repeat, REPEATED_FLOW), with a
  policy whose scores compare across boxes (`comparable_scores`: feature_score, and packman ranking its
  candidates), is picked from by regret instead: each box's two best placements; preferred: an earlier container,
  then the best placement's score plus PICK_REGRET times its lead over the second best (what the box
  loses if it waits), then the lowest z and the larger box. Its roll-outs run only where no further
  container may open, and compare placed volume and open containers alone (ties to the preferred
  box): while another container may open, every rolled-out box is placed, so a roll-out tells the
  options apart by nothing real (see REGRET_BUFFER). There instead, the best PICK_NEXT options are
  each judged by the place they leave: the option is placed on a copy, every other buffered box is
  ranked again there, and the best of their preferences (the same regret key), where it lies in the
  same container, adds NEXT_WEIGHT times its score-plus-regret to the option's own; the highest sum
  wins, ties to the preferred option (a placement that makes a good place for another buffered box
  beats one that fits as well and makes none). Under support "none",
  with at least FLAT_FIRST_BUFFER boxes buffered, flat first: the pick is made as if the corners rule
  held (every corner of the footprint at the resting level, so no box bridges a gap and leaves a
  hollow under it) while some buffered box fits that way, and under "none" only when none does.
- Order "given": every box in the listed order, each decision a look-ahead over the next boxes of
  the list; past its time budget (ORDER_GIVEN_SECONDS) the remaining decisions are the policy's own
  (a policy that plans for the rest of the list, forecast's `given` copy, stops planning there too).
- Order "free": the boxes sorted by each of FREE_ORDERINGS in turn (descending, stable), each order
  placed greedily with the policy; the best by the value below is kept. The first pass of all (a block
  build, below, where there is one, else the first ordering) runs to the end; a further pass starts only
  when the time so far plus the mean pass of its kind (greedy, block build, piloted build) fits the budget
  (free_budget), and a greedy pass still running at the end of the budget is abandoned (the first
  ordering after block builds has no mean yet: a slow policy's pass over a truck overran it by 0.8 s).
  Where the order has one container type and its boxes repeat (on average at least BLOCK_COPIES copies
  of each kind), block building (blocks.py) is tried too, before the orderings:
  - each anchor order x block score, within half the budget (the first of them is then the trial that
    always runs);
  - where the order is one container's worth (by volume, or only one more may open), the ways of the
    first block score first, then the PILOT_WAYS best of them built again with a pilot over the
    BLOCK_PILOT best blocks at each step, while they are expected to end within PILOT_SHARE of the
    budget, then the other ways;
  - where it needs several containers, first column generation (columns.py: how many containers of
    each mix of kinds, by a linear and an integer programme over guillotine layouts, within
    COLUMN_SHARE of the budget), then, after the block builds, repeated patterns (patterns.py: each
    container's mix of kinds, by a pilot over one-container fills made by the block builds and the
    sorted greedy passes, the pilot stopping at PATTERN_SHARE of the budget);
  - after the first ordering where a block, pattern or column plan beats it, else after the last one,
    BLOCK_RESTARTS randomised builds of the way that built best (seeded like the climb below), while
    the budget lasts.
  Where the boxes do not repeat (fewer copies a kind), carry no weights and are at most DISTINCT_MAX,
  the DISTINCT_WAYS block builds run first instead, each block a single box (within half the budget, the
  first of them always).
  The gaps blocks leave are filled by the policy. Then a hill climb: the best greedy order so far with a
  few boxes moved a few places, placed greedily and kept when it packs better, for at most FREE_WORK box
  placements in all, while the budget lasts, and until the plan holds every box in as few containers as
  their volume allows. Its random numbers come from a generator seeded by the boxes' sizes, so the same
  order gets the same plan whenever as many passes fit its budget (a dry run and the real order agree).
  The value: (placed volume, lower cost, fewer containers, less volume in the last container). Where
  boxes have weights or max_loads, BEARING_ORDERING is tried first. With several container types, each
  ordering is tried with the cheapest-type rule and then with each type preferred for every new
  container (where it holds the box; state.prefer), the budget multiplied by those choices (at most
  ORDER_FREE_SECONDS' ceiling); the hill climb keeps the best trial's rule.
  The returned steps are in loading order and were applied in that order by the engine, so every box
  rests only on boxes loaded before it.
"""

from __future__ import annotations

import random
import time
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from service.engine import Box, InvalidInput, Placement, ShipmentState, Support
from service.policies import Policy

from . import blocks, columns, guillotine, patterns
from .blocks import ANCHOR_ORDERS, BLOCK_SCORES, BlockScore

LOOKAHEAD_K = 3
"""Candidates of the box in hand that are rolled out (3: about 4 ms p50 at depth 5 on 16 x 80x45x45,
inside the 5 ms budget; tests/benchmarks/bench_planning.py)."""
LOOKAHEAD_WIDE_K = 10
"""Candidates of the box in hand that are rolled out in a small container (LOOKAHEAD_WIDE_CELLS): the
seed's top-K."""
LOOKAHEAD_WIDE_CELLS = 2048
"""Where no further container may open and the container has at most this many heightmap cells (L x W),
LOOKAHEAD_WIDE_K candidates are rolled out, not LOOKAHEAD_K: a roll-out placement costs little there
(the 80 x 45 cut container, 3600 cells, keeps 3 for its 5 ms budget). Tuning seeds, forecast, a look-ahead
of 5, RS fill % (100 episodes each), K = 3 -> 10: none 87.21 / 86.89 / 86.88 -> 88.47 / 88.11 / 86.79
(seeds 1000 / 2000 / 3000), corners 82.70 / 83.11 / 82.40 -> 83.91 / 83.31 / 84.37, upright 64.74 /
61.06 -> 66.42 / 65.72; at seed 1000, 107 episodes better and 76 worse (sign test p = 0.03); a decision
about 3.5 against 1.1 ms (p50). Where another container may open, every rolled-out box is placed anyway
and 10 candidates only gave the comparison more ties to break by chance: imm-like (30 problems) 21.33 /
22.83 -> 21.53 / 22.77 containers a problem (seeds 1000 / 2000), imm-tiling 11.60 -> 11.63 (1000)."""
LOOKAHEAD_DEPTH = 5
"""Upcoming boxes a roll-out places at most (the rest of a longer list is ignored)."""
PICK_ROLLOUTS = 3
"""Buffered boxes whose placement is rolled out before a pick."""
REGRET_BUFFER = 10
"""Buffered boxes from which a pick is made by regret (module docstring), but for a flow over several
containers whose boxes repeat (REPEATED_FLOW). Tuning seeds, feature_score, a buffer of 10, the
lowest-level pick -> by regret: cut 10 episodes at seeds 1000 / 2000, 13.0 / 13.0 -> 12.3 / 12.4
containers; RS 40 at seed 1000, none / corners / upright 97.6 / 96.5 / 89.4 -> 97.8 / 97.5 / 89.6 %;
br-like 6 at seed 1000 67.9 -> 71.9 % (20 at seed 3000: 71.0 -> 73.3); parcels 20 at seeds 1000 / 2000
48.6 / 49.7 -> 49.8 / 51.1 %; imm-like 30 at seeds 2000 / 3000, 23.7 / 25.5 -> 23.7 / 25.4 containers
a problem (by regret there too: 24.0 / 25.9, with roll-outs 23.8 / 25.8, hence REPEATED_FLOW). With
this threshold lowered to the buffer, smaller buffers: parcels with 3 boxes 48.9 -> 47.2 (seed 2000:
48.9 -> 49.8), with 5 50.0 -> 48.3, with 8 49.1 -> 50.0; cut with 5 12.9 -> 13.0; RS with 3, corners /
upright 88.1 / 72.8 -> 90.8 / 75.1: mixed, so they keep the lowest-level pick. The best score alone (no
regret, no roll-out) packed cut about as well (12.5 / 12.3) and the parcels 2.2 points worse: a box kept
upright has fewer orientations to score, so its best score is lower, and it waited until nothing took
it. With it, roll-outs of the best 3 in a multi-container flow packed cut worse (12.8 / 12.6 by volume and
open containers, 12.8 / 12.7 with the sum of scores too). Only for scores that compare across boxes: with
WallE's (terms in cells and cm) RS corners 96.0 -> 84.0 % and cut 13.5 -> 13.8 containers (6 episodes),
walle_seed's 96.1 -> 87.1 and 13.7 -> 13.8."""
REPEATED_FLOW = 0.5
"""From this ShipmentState.repetition (the share of boxes of a kind seen before) a flow over several
containers is picked from as from a small buffer whatever its size: there the lowest level and the
larger box build like boxes into layers, and roll-outs of the buffered boxes foretell the next ones
(imm-like above). Cut pieces and mixed parcels do not repeat (0); imm-like problems repeat (near 1)."""
DEEP_PICK_CELLS = 4096
"""Containers of at most this many heightmap cells (L x W: a 64 x 64 floor) are picked from with every
buffered box's placement rolled out (not only the best PICK_ROLLOUTS), each roll-out over all the other
buffered boxes (at least LOOKAHEAD_DEPTH boxes, the upcoming ones after them): there a roll-out placement
costs little. Tuning seeds, forecast, a buffer of 10, before -> after: RS fill % (100 episodes each)
none 97.56 / 97.69 / 97.35 -> 98.01 / 97.86 / 97.93 (seeds 1000 / 2000 / 3000), corners 97.17 / 97.36 ->
97.87 / 97.70, upright 89.76 / 89.90 -> 90.65 / 91.22; containers a problem (30 each) imm-like 21.70 /
23.80 -> 21.60 / 23.43, imm-tiling 11.70 / 13.93 -> 11.60 / 13.90. A pick in a 10 x 10 bin then takes
about 4 ms (p50; 1.2 before). The best 6 rolled out packed within 0.3 of all 10 either way. In a 587 x
233 truck all 10 packed 75.25 -> 74.79 (10 BR-like trucks, seed 1000) for a pick p99 of 222 against 47
ms, hence the size gate. A buffer of 3 rolls out as before (its 3 options, each over the other 2)."""
PICK_NEXT = 3
"""Options of a wide pick, where another container may still open, that are judged by the best next
pick they leave (module docstring). Cut 10 / parcels 20 episodes at seeds 1000 / 2000, feature_score, a
buffer of 10, the regret pick -> judged by the next pick (NEXT_WEIGHT 0.5): cut 12.3 / 12.4 -> 12.0 /
12.1 containers (11.77 / 11.81 -> 11.60 / 11.66 with the last container's fill), parcels 49.7 / 51.1
-> 51.3 / 52.4 %, weighted parcels (150 kg pallets, 10 at each seed) 39.1 / 40.6 -> 38.7 / 40.5 %,
where weight more than space closes a pallet; 2 options: cut 12.2 at seed 1000; the next pick over the 5
best-preferred boxes only (not all): 12.4, so the gain is in boxes the first ranking put low, which the
option makes a place for. Where no other container may open the roll-outs stay: one bin or truck by the
next pick, RS corners / upright 40 at seed 1000 97.5 / 89.6 -> 97.8 / 89.4, br-like 6 at seed 1000
71.9 -> 75.2 but 20 at seed 3000 73.3 -> 72.0. It costs PICK_NEXT x (buffer - 1) more rankings: a
pick from 10 on cut 2.0 -> 7.8 ms p50 on a quiet machine (tests/benchmarks/bench_planning.py --episodes
3 --buffers 10; the budget is 10 ms, and 2 options are a third less work)."""
NEXT_WEIGHT = 0.5
"""Weight of the best next pick's score-plus-regret (PICK_NEXT). Cut 10 episodes at seed 1000: 0.25 ->
12.3 containers, 0.5 -> 12.0, 0.75 -> 12.1, 1 -> 12.2."""
PICK_REGRET = 2.0
"""Weight of a buffered box's regret (its best placement's score less its second best's) in a wide pick.
Cut 10 / parcels 20 episodes at seed 1000, a buffer of 10: 1 -> 12.4 containers / 49.1 %, 2 -> 12.3 /
49.8, 4 -> 12.7 / 48.9."""
FLAT_FIRST_BUFFER = 7
"""Buffered boxes from which a pick under support "none" places flat first (module docstring). RS
tuning episodes (support none, 100 each at seeds 1000 / 2000, feature_score), fill % without -> with:
a buffer of 3 91.0 -> 90.3 / 90.3 -> 90.3 (seed 3000: 90.5 -> 89.9), of 5 93.9 -> 93.9 / 93.4 -> 93.0,
of 6 94.6 -> 95.1 / 94.5 -> 94.3, of 7 94.4 -> 95.4 / 94.5 -> 95.2, of 10 96.0 -> 97.5 / 96.1 -> 97.1.
A small buffer often holds no box that fits flat, and then a box that bridges now beats one that fits
flat only later."""
ORDER_GIVEN_SECONDS = 8.0
"""Budget of an order in the given sequence: past it, decisions no longer look ahead, nor plan (forecast)."""
ORDER_FREE_SECONDS = (0.9, 9.0)
"""Budget of a free order: 0.9 s for up to 400 boxes, rising linearly to 9 s at 5000 (free_budget)."""

FREE_RESTARTS = 200
"""Perturbed orders a free order tries at most, after its sort keys."""
FREE_WORK = 1500
"""Box placements the perturbations of a free order may make in all (FREE_WORK // n orders of n boxes,
at most FREE_RESTARTS): a count, not a time, so that a dry run and the real order agree; the time
budget still stops them on a slow machine."""
BLOCK_RESTARTS = 48
"""Randomised block-building restarts a free order of one container type tries at most (blocks.py): a
count, seeded by the boxes' sizes, for the same reason as FREE_WORK."""
BLOCK_PILOT = 8
"""Blocks a piloted build tries at each step (blocks.build's pilot), where the order is one container's
worth. On BR-like instances of the tuning seeds (20 at seed 1000), one deterministic build packs 82.7 to
85.8 %, the same build piloted over the 3 best blocks 86.9 to 89.5 % (best of the four ways: 86.6 -> 90.6)
at about ten times the cost. The whole planner, with two piloted ways within 0.8 of the budget: 88.1 ->
89.9 % (seed 2000: 88.6 -> 89.7); 4 blocks, 4 ways, or 4 of each within 0.9 of the budget: 89.7 to 89.9.
Measured again at stop 24 on a machine about 2.5 times as fast (30 BR-like instances, seeds 1000 / 2000),
by the pilot's width: 3 -> 90.6 / 90.7 %, 4 -> 90.8 / 90.9, 5 -> 90.9 / 91.1, 6 -> 91.1 / -, 8 -> 91.3 /
91.3, 10 -> 91.1 / 91.3; with the budget cut by 2.5 (as slow a machine as stop 23's), 3 -> 90.6 / 90.6 and
8 -> 90.8 / 90.7. Past the budget a piloted build goes on unpiloted, so a wider pilot costs a slow machine
little."""
PILOT_WAYS = 2
"""The best container-after-container ways (by their deterministic build) that are built again piloted."""
PILOT_SHARE = 0.8
"""The share of the budget by which a piloted build must be expected to end to start."""
PATTERN_SHARE = 0.5
"""The share of a free order's budget by which the pilot of repeated patterns (patterns.py) stops."""
COLUMN_SHARE = 0.6
"""The share of a free order's budget column generation (columns.py) may take before the block builds.
Its integer solution is often as few containers as the layouts allow, but its pricing rounds take a few
tenths of a second on an order of about 100 boxes: on thpack9-like orders (imm-like and imm-tiling, 30
problems each at tuning seeds 1000 / 2000 / 3000, forecast, the 0.9 s budget) 0.25 -> 0.6 packed two
problems of seed 1000's imm-like set in one container fewer each (574 -> 572) and left the other 178 as
they were; 0.45 and 0.8 packed as 0.6 (imm-like, seeds 1000 and 2000), so the middle of that plateau.
The block builds and the patterns keep their own share (up to half the budget): where the columns take
longer than that, they are skipped and the sorted passes and the climb use the rest."""
DISTINCT_WAYS: tuple[tuple[str, BlockScore], ...] = (
    ("wall", BLOCK_SCORES[0][1]),
    ("level", BLOCK_SCORES[0][1]),
)
"""The block builds a free order of distinct boxes (fewer than BLOCK_COPIES copies a kind on average)
tries first: each block is then one box, the one that best fits the anchor's flat region, so the build
chooses boxes for the space where the sorted greedy passes choose a space for each box in turn. On cut
orders of the tuning seeds (10 at seed 1000, 520 boxes, 10 containers' worth), one build: wall 11, 11,
11, 11, 11, 11 containers and level 11, 11, 12, 11, 11, 12 on the first six (the sorted greedy passes:
12 each), "largest box first" 12 each, kinds first 16; the whole planner 1.200 -> 1.100 containers per
optimal one (seed 2000: 1.110), parcels 59.8 % either way, randomised restarts of the better way (8) or
more of the budget for the builds (0.8) no better. Not where boxes carry weights or max_loads (weighted
parcels: 41.4 -> 35.7 %, and one build took 15 s) or past DISTINCT_MAX boxes."""
DISTINCT_MAX = 1000
"""The most boxes a free order of distinct boxes is block-built for: a build asks every remaining kind at
every anchor and after every container, so it grows with the square of the boxes (cut boxes: 1041 in
2.1 s against a budget of 2.0 s, 2100 in 7.5 s against 3.9 s)."""
BLOCK_COPIES = 2
"""Block building is tried where the boxes come in kinds of at least this many copies on average (a
block of one box is a single placement, which the sort keys already try, with the policy)."""
FREE_SHIFT = 8
"""How many places a perturbation moves a box at most."""
FREE_SHIFT_SHARE = 20
"""A perturbation moves 1 to 1 + n / FREE_SHIFT_SHARE of the n boxes."""

Value = tuple[int, int, float]


@dataclass(frozen=True)
class Pick:
    index: int
    """Which of the buffered boxes (0-based, in the order given)."""
    placement: Placement


@dataclass(frozen=True)
class Plan:
    steps: tuple[tuple[int, Placement], ...]
    """(index of the box in the order as given, its placement), in loading order."""
    unplaced: tuple[int, ...]
    """Indices of the boxes that fit nowhere, ascending."""
    state: ShipmentState
    """The state after every step (a copy: the state planned from is unchanged)."""
    orderings_tried: int = 1
    """Free orders: the sort keys tried (each one greedy pass)."""
    perturbations_tried: int = 0
    """Free orders: the perturbed orders tried after the sort keys (each one greedy pass)."""
    blocks_tried: int = 0
    """Free orders: the block-building constructions tried (blocks.py)."""
    patterns_tried: int = 0
    """Free orders: the repeated-pattern constructions tried (patterns.py: 0 or 1)."""
    piloted_tried: int = 0
    """Free orders: the block builds tried with a pilot at each block (blocks.build's pilot)."""
    columns_tried: int = 0
    """Free orders: the column-generation constructions tried (columns.py: 0 or 1)."""

    @property
    def containers_used(self) -> int:
        return self.state.n_open

    @property
    def fill(self) -> float:
        return self.state.fill


def candidates(policy: Policy, state: ShipmentState, box: Box, k: int) -> list[Placement]:
    """The policy's k best placements, best first: `rank` where it has one, else its single choice.

    Raises InvalidInput when the box fits no container in any allowed orientation.
    """
    rank: Callable[[ShipmentState, Box, int], list[Placement]] | None = getattr(policy, "rank", None)
    if rank is not None and k > 1:
        return rank(state, box, k)
    choice = policy.choose(state, box)
    return [] if choice is None else [choice]


def _planning(policy: Policy) -> Policy:
    """The policy as the planners rank with it (`planning()`, e.g. FeatureScore's, which keeps the seed's
    points where a decision made alone searches every cell), itself where it has no such view. A decision
    that sees nothing more than the box in hand is the policy's own."""
    view: Callable[[], Policy] | None = getattr(policy, "planning", None)
    return policy if view is None else view()


def _score(p: Placement) -> float:
    return 0.0 if p.score is None else float(p.score)


def _rollout(policy: Policy, state: ShipmentState, boxes: Sequence[Box], score: float) -> Value:
    """Place `boxes` in turn on `state` (changed: pass a copy); its value, `score` the first step's."""
    for box in boxes:
        try:
            p = policy.choose(state, box)
        except InvalidInput:
            continue
        if p is None:
            continue
        state.place(p, box)
        score += _score(p)
    return int(state.packed_volume.sum()), -state.n_open, score


def lookahead(
    policy: Policy,
    state: ShipmentState,
    box: Box,
    upcoming: Sequence[Box] = (),
    k: int = LOOKAHEAD_K,
    depth: int = LOOKAHEAD_DEPTH,
) -> Placement | None:
    """Where `box` goes, knowing the boxes that come after it; None when it fits nowhere."""
    slot = _planned(policy, state, box, one_off=True)
    if slot is not None:
        return slot[1]  # a plan for the rest of the flow chose it (forecast), knowing more than the list
    future = list(upcoming[:depth])
    if not future:
        return next(iter(candidates(policy, state, box, 1)), None)
    if not _another_may_open(state) and _floor_cells(state) <= LOOKAHEAD_WIDE_CELLS:
        k = max(k, LOOKAHEAD_WIDE_K)  # the last small container: more candidates (LOOKAHEAD_WIDE_CELLS)
    ranked = candidates(policy, state, box, k)
    if len(ranked) <= 1:
        return ranked[0] if ranked else None
    view = _planning(policy)
    scores_count = _searches_alike(policy, view, state, box)
    best, best_value = ranked[0], None
    for p in ranked:
        trial = state.copy()
        trial.place(p, box)
        value = _rollout(view, trial, future, _score(p))
        if not scores_count:
            value = (*value[:2], 0.0)
        if best_value is None or value > best_value:
            best, best_value = p, value
    return best


def _planned(
    policy: Policy, state: ShipmentState, box: Box, one_off: bool, sample: bool = True
) -> tuple[int, Placement] | None:
    """(its place in the plan's loading order, the slot) where the policy follows a plan for the rest of
    the flow and holds a ready slot for `box` (Forecast.planned), else None. `sample`: as there."""
    planned: Callable[[ShipmentState, Box, bool, bool], tuple[int, Placement] | None] | None = getattr(
        policy, "planned", None)
    return None if planned is None else planned(state, box, one_off, sample)


def _searches_alike(policy: Policy, view: Policy, state: ShipmentState, box: Box) -> bool:
    """Whether the planning view searches for `box` as the policy's own decision does (`searches()`, where
    both say), so that the scores of its roll-outs weigh the candidates (module docstring, look-ahead)."""
    if view is policy:
        return True
    mine: Callable[[ShipmentState, Box], str | None] | None = getattr(policy, "searches", None)
    theirs: Callable[[ShipmentState, Box], str | None] | None = getattr(view, "searches", None)
    return mine is None or theirs is None or mine(state, box) == theirs(state, box)


def _another_may_open(state: ShipmentState) -> bool:
    """Whether a container beyond the open ones may still open (a roll-out's boxes are then all placed)."""
    return state.max_containers > max(state.n_open, 1)


def _floor_cells(state: ShipmentState) -> int:
    """The largest heightmap (L x W cells) among the state's container types: what a roll-out placement
    costs grows with it (DEEP_PICK_CELLS, LOOKAHEAD_WIDE_CELLS)."""
    return max(t.cells for t in state.types)


def _preference(p: Placement) -> tuple[int, int, int, float]:
    return (-p.container, -p.z, p.volume, _score(p))


def _by_regret(ranked: Sequence[Placement]) -> tuple[float, ...]:
    """A wide pick's preference of a box from its best placements, best first (module docstring); a
    box with one placement has no regret, and a policy without scores ranks by level and size alone."""
    best = ranked[0]
    regret = _score(best) - _score(ranked[1]) if len(ranked) > 1 else 0.0
    return (-best.container, _score(best) + PICK_REGRET * regret, -best.z, best.volume)


def pick(
    policy: Policy,
    state: ShipmentState,
    boxes: Sequence[Box],
    upcoming: Sequence[Box] = (),
    rollouts: int = PICK_ROLLOUTS,
    depth: int = LOOKAHEAD_DEPTH,
) -> Pick | None:
    """Which buffered box to place now and where; None when none of them fits anywhere.

    Raises InvalidInput when a buffered box fits no container in any allowed orientation.
    """
    # a plan for the rest of the flow (forecast): its earliest ready slot among the buffered boxes; only
    # the scheduled plan's slots, whose positions compare across boxes (no plan is made per box); the
    # boxes a pick has placed are those it preferred, not a sample of the flow (sample=False)
    slots = [(s[0], i, s[1]) for i, box in enumerate(boxes) if (s := _planned(policy, state, box, False, False))]
    if slots:
        _, i, p = min(slots, key=lambda s: (s[0], s[1]))
        return Pick(i, p)
    if len(boxes) + len(upcoming) > 1:
        policy = _planning(policy)
    if state.support is Support.NONE and len(boxes) >= FLAT_FIRST_BUFFER:
        # flat first (module docstring): the pick as if the corners rule held, while some box fits so
        flat = state.copy()
        flat.support = Support.CORNERS
        chosen = pick(policy, flat, boxes, upcoming, rollouts, depth)
        if chosen is not None:
            return chosen
    several = _another_may_open(state)
    comparable = bool(getattr(policy, "comparable_scores", False))
    wide = comparable and len(boxes) >= REGRET_BUFFER and not (several and state.repetition >= REPEATED_FLOW)
    options: list[tuple[tuple[float, ...], int, Placement]] = []
    for i, box in enumerate(boxes):
        ranked = candidates(policy, state, box, 2 if wide else 1)
        if ranked:
            options.append((_by_regret(ranked) if wide else _preference(ranked[0]), i, ranked[0]))
    if not options:
        return None
    # best preference first; equal preferences keep the buffer's order
    options.sort(key=lambda o: (tuple(-v for v in o[0]), o[1]))
    if wide and several:
        # every rolled-out box would be placed, so a roll-out tells nothing (REGRET_BUFFER): the place an
        # option leaves for the next pick does (PICK_NEXT)
        return _by_next_pick(policy, state, boxes, options)
    if rollouts <= 1 or len(boxes) + len(upcoming) <= 1:
        return Pick(options[0][1], options[0][2])
    if _floor_cells(state) <= DEEP_PICK_CELLS:
        # a small container: every option rolled out over every other box within reach (DEEP_PICK_CELLS)
        rollouts, depth = max(rollouts, len(options)), max(depth, len(boxes) - 1)
    best, best_value = options[0], None
    for option in options[:rollouts]:
        _, i, p = option
        rest = [b for j, b in enumerate(boxes) if j != i] + list(upcoming)
        trial = state.copy()
        trial.place(p, boxes[i])
        value = _rollout(policy, trial, rest[:depth], _score(p))
        if wide:
            value = (*value[:2], 0.0)  # volume and containers alone: ties keep the preferred box
        if best_value is None or value > best_value:
            best, best_value = option, value
    return Pick(best[1], best[2])


def _by_next_pick(
    policy: Policy,
    state: ShipmentState,
    boxes: Sequence[Box],
    options: Sequence[tuple[tuple[float, ...], int, Placement]],
) -> Pick:
    """The best of the first PICK_NEXT `options` (sorted, best preference first) by the next pick it
    leaves in its container (module docstring)."""
    best: tuple[tuple[float, float], int, Placement] | None = None
    for preference, i, p in options[:PICK_NEXT]:
        trial = state.copy()
        trial.place(p, boxes[i])
        follow: tuple[float, ...] | None = None
        for j, box in enumerate(boxes):
            if j == i:
                continue
            ranked = candidates(policy, trial, box, 2)
            if ranked:
                key = _by_regret(ranked)
                if follow is None or key > follow:
                    follow = key
        gain = NEXT_WEIGHT * follow[1] if follow is not None and follow[0] == preference[0] else 0.0
        value = (preference[0], preference[1] + gain)
        if best is None or value > best[0]:
            best = (value, i, p)
    assert best is not None  # options is not empty
    return Pick(best[1], best[2])


def plan_given(
    policy: Policy,
    state: ShipmentState,
    boxes: Sequence[Box],
    k: int = LOOKAHEAD_K,
    depth: int = LOOKAHEAD_DEPTH,
    seconds: float = ORDER_GIVEN_SECONDS,
) -> Plan:
    """Every box in the listed order, each decision seeing the next `depth` boxes of the list; a policy
    that plans for the rest of a flow (forecast: `given`) plans for the rest of the list."""
    deadline = time.perf_counter() + seconds
    given: Callable[[Sequence[Box], float | None], Policy] | None = getattr(policy, "given", None)
    if given is not None:
        policy = given(boxes, deadline)  # its plans stop at the order's deadline too
    offer: Callable[[int], None] | None = getattr(policy, "offer", None)

    def decide(trial: ShipmentState, i: int) -> Placement | None:
        if offer is not None:
            offer(i)
        rest = boxes[i + 1 : i + 1 + depth] if time.perf_counter() < deadline else ()
        return lookahead(policy, trial, boxes[i], rest, k, depth)

    return _place_in_order(state, boxes, range(len(boxes)), decide)


def _two_largest(box: Box) -> int:
    a, b, _ = sorted(box.sides, reverse=True)
    return a * b


FREE_ORDERINGS: tuple[tuple[str, Callable[[Box], tuple[int, ...]]], ...] = (
    ("volume", lambda b: (b.volume, max(b.sides))),
    ("longest side", lambda b: (max(b.sides), b.volume)),
    ("base area", lambda b: (_two_largest(b), b.volume)),
    ("height", lambda b: (b.height, b.volume)),
)
"""The sort keys a free order tries, in turn (each descending)."""

BEARING_ORDERING: tuple[str, Callable[[Box], tuple[float, ...]]] = (
    "sturdy and heavy first", lambda b: (b.capacity, b.weight, b.volume)
)
"""Tried first in a free order where some box has a weight or a max_load: boxes that carry more go in
first (unlimited ones before any with a max_load, fragile ones last), heavier before lighter, so what
may not carry much ends up on top. Orders without weights try FREE_ORDERINGS alone, as before."""


def free_budget(n_boxes: int) -> float:
    """Seconds a free order of n boxes may spend trying orderings (ORDER_FREE_SECONDS)."""
    low, high = ORDER_FREE_SECONDS
    if n_boxes <= 400:
        return low
    return min(high, low + (n_boxes - 400) * (high - low) / 4600)


def _place_in_order(
    state: ShipmentState,
    boxes: Sequence[Box],
    order: Sequence[int],
    decide: Callable[[ShipmentState, int], Placement | None],
    prefer: int | None = None,
    stop: float | None = None,
) -> Plan:
    """Place boxes[i] for i in `order` on a copy of `state`, each where decide(copy, i) says; a box it
    answers None for (or that fits no empty container) is unplaced. `prefer`: the container type the
    copy opens new containers with (state.prefer), where given. Raises _Overrun when
    time.perf_counter() passes `stop` before the last box (a pass that would overrun a budget)."""
    trial = state.copy()
    if prefer is not None:
        trial.prefer = prefer
    steps: list[tuple[int, Placement]] = []
    unplaced: list[int] = []
    for i in order:
        if stop is not None and time.perf_counter() > stop:
            raise _Overrun
        try:
            p = decide(trial, i)
        except InvalidInput:
            p = None
        if p is None:
            unplaced.append(i)
            continue
        trial.place(p, boxes[i])
        steps.append((i, p))
    return Plan(tuple(steps), tuple(sorted(unplaced)), trial)


class _Overrun(Exception):
    """A pass stopped at its deadline (_place_in_order's stop)."""


def _greedy(
    policy: Policy,
    state: ShipmentState,
    boxes: Sequence[Box],
    order: Sequence[int],
    prefer: int | None = None,
    stop: float | None = None,
) -> Plan:
    return _place_in_order(state, boxes, order, lambda trial, i: policy.choose(trial, boxes[i]), prefer, stop)


def _value(plan: Plan) -> tuple[int, float, int, int]:
    """Placed volume, then the lower cost of the containers (container types), then fewer containers,
    then less volume in the last container (the one a better plan would save)."""
    state = plan.state
    last = int(state.packed_volume[state.n_open - 1]) if state.n_open else 0
    return int(state.packed_volume.sum()), -state.cost, -state.n_open, -last


def plan_free(
    policy: Policy, state: ShipmentState, boxes: Sequence[Box], seconds: float | None = None
) -> Plan:
    """A whole order in the sequence the planner chooses (see the module docstring)."""
    policy = _planning(policy)
    budget = free_budget(len(boxes)) if seconds is None else seconds
    started = time.perf_counter()
    best: Plan | None = None
    tried = 0
    weighed = any(b.weight > 0 or b.max_load is not None for b in boxes)
    orderings: Sequence[tuple[str, Callable[[Box], tuple[float, ...]]]] = (
        (BEARING_ORDERING, *FREE_ORDERINGS) if weighed else FREE_ORDERINGS
    )
    # container types: each ordering also with each type preferred for new containers, in as much more
    # time (up to the budget's ceiling)
    typed = not state.uniform and len(state.sequence) < state.max_containers
    choices: tuple[int | None, ...] = (None, *range(len(state.types))) if typed else (None,)
    trials = [(key, prefer) for _, key in orderings for prefer in choices]
    if typed and seconds is None:
        budget = min(ORDER_FREE_SECONDS[1], budget * len(choices))

    # the mean pass of each kind so far: a block build may cost a fifth of a greedy pass, so a mean over
    # both would let a greedy pass overrun the budget
    spent = {"blocks": [0.0, 0], "greedy": [0.0, 0], "patterns": [0.0, 0], "pilot": [0.0, 0], "columns": [0.0, 0]}

    def fits_budget(kind: str = "greedy", share: float = 1.0) -> bool:
        elapsed = time.perf_counter() - started
        total, count = spent[kind]
        return not tried or elapsed + (total / count if count else 0.0) <= budget * share

    def keep(plan: Plan, kind: str, started_at: float) -> None:
        """Count the pass (and its time, for its kind) and keep its plan where it is the best so far."""
        nonlocal best, tried
        spent[kind][0] += time.perf_counter() - started_at
        spent[kind][1] += 1
        tried += 1
        if best is None or _value(plan) > _value(best):
            best = plan

    rng = random.Random(zlib.crc32(repr([b.sides for b in boxes]).encode()))
    # block building (blocks.py) for a single container type: each anchor order and block score, then
    # randomised restarts of the way that built the best of them
    ways = [(order, score) for order in ANCHOR_ORDERS for _, score in BLOCK_SCORES]
    repeats = state.uniform and len(set(boxes)) * BLOCK_COPIES <= len(boxes)
    n_builds = len(ways) + BLOCK_RESTARTS if repeats else 0
    if state.uniform and not repeats and not weighed and len(boxes) <= DISTINCT_MAX:
        # distinct boxes: builds of single boxes, each anchor's best (DISTINCT_WAYS)
        ways = list(DISTINCT_WAYS)
        n_builds = len(ways)
    n_blocks = 0
    best_way: tuple[Plan, tuple[str, BlockScore]] | None = None
    built: list[tuple[tuple[int, float, int, int], int]] = []  # (value, index in ways) of each deterministic build

    def build_blocks(until: int, share: float) -> None:
        nonlocal n_blocks, best_way
        while n_blocks < min(until, n_builds) and fits_budget("blocks", share) and not (best and _complete(best)):
            t0 = time.perf_counter()
            deterministic = n_blocks < len(ways)
            if deterministic:
                order, score = ways[n_blocks]
            else:
                assert best_way is not None
                order, score = best_way[1]
            steps, unplaced, after = blocks.build(policy, state, boxes, order, score, None if deterministic else rng)
            plan = Plan(tuple(steps), tuple(unplaced), after)
            keep(plan, "blocks", t0)
            if deterministic:
                built.append((_value(plan), n_blocks))
                if best_way is None or _value(plan) > _value(best_way[0]):
                    best_way = (plan, (order, score))
            n_blocks += 1

    # the deterministic block builds first: they cost a fraction of a greedy pass of a slow policy; at most
    # half the budget, so that the first greedy pass (of a cost not known yet) still fits on a large order
    several = state.max_containers - state.n_open > 1 and sum(b.volume for b in boxes) > state.container.volume
    n_patterns = n_piloted = n_columns = 0
    if repeats and several:
        # the mix of kinds per container as a cutting-stock problem, first: a few layouts and two small
        # linear programmes, where its plan often needs as few containers as the volume allows; the
        # optimiser's first import is not the order's time
        started += columns.load()
        t0 = time.perf_counter()
        solved = columns.build(state, boxes, t0 + budget * COLUMN_SHARE)
        if solved is not None:
            # what the patterns leave, by the policy, largest first
            rest = _greedy(policy, solved.state, boxes, solved.left)
            keep(Plan((*solved.steps, *rest.steps), rest.unplaced, rest.state), "columns", t0)
            n_columns = 1
    if repeats and not several:
        # one container's worth: first the container-after-container ways of the first block score (the
        # best plain builds on BR-like orders: 84.5 and 85.8 % against 82.7 and 83.1 with the other), then
        # the better of them again with a pilot at each block, then the other ways
        first = BLOCK_SCORES[0][1]
        ways.sort(key=lambda way: (way[1] is not first, way[0] == blocks.KINDS_FIRST))
        build_blocks(sum(1 for order, score in ways if score is first and order != blocks.KINDS_FIRST), 0.5)
        ranked = sorted(built, key=lambda vi: (vi[0], -vi[1]), reverse=True)  # most packed first, ties in order
        for anchor_order, block_score in [ways[i] for _, i in ranked][:PILOT_WAYS]:
            if not fits_budget("pilot", PILOT_SHARE) or (best and _complete(best)):
                break
            t0 = time.perf_counter()
            steps, unplaced, after = blocks.build(
                policy, state, boxes, anchor_order, block_score, None, BLOCK_PILOT, started + budget
            )
            keep(Plan(tuple(steps), tuple(unplaced), after), "pilot", t0)
            n_piloted += 1
    build_blocks(len(ways), 0.5)
    # repeated patterns where the order needs several containers: which mix of kinds each one holds
    if repeats and several and fits_budget("blocks", 0.5) and not (best and _complete(best)):

        def fill_one(empty: ShipmentState, offered: Sequence[Box]) -> list[list[tuple[int, Placement]]]:
            """Each block build, each sorted greedy pass and the guillotine fills (guillotine.py) of the
            offered boxes into one container."""
            fills = [blocks.build(policy, empty, offered, order, score)[0] for order, score in ways]
            for _, key in FREE_ORDERINGS:
                order = sorted(range(len(offered)), key=lambda i: key(offered[i]), reverse=True)
                fills.append(list(_greedy(policy, empty, offered, order).steps))
            return fills + guillotine.fills(empty, offered, started + budget * PATTERN_SHARE)

        t0 = time.perf_counter()
        steps, unplaced, after = patterns.build(
            state, boxes, fill_one, started + budget * PATTERN_SHARE, started + budget
        )
        keep(Plan(tuple(steps), tuple(unplaced), after), "patterns", t0)
        n_patterns = 1
    # the climb starts from the best greedy order (a block plan has no order to perturb)
    best_trial: tuple[list[int], int | None] = ([], None)
    best_greedy: Plan | None = None
    by_keys = 0
    for key, prefer in trials:
        if by_keys == 1 and best is not best_greedy:
            # a block or pattern plan beats the first sort key: the randomised builds of the way that
            # built best get the budget before the other sort keys (on BR-like orders a greedy pass of
            # feature_score costs as much as 10-30 block builds, and blocks pack one container best)
            build_blocks(n_builds, 1.0)
        if not fits_budget():
            break
        t0 = time.perf_counter()
        order = sorted(range(len(boxes)), key=lambda i: key(boxes[i]), reverse=True)
        # where a plan exists, a pass (of a cost not known yet: the first) that would overrun stops
        try:
            plan = _greedy(policy, state, boxes, order, prefer, None if best is None else started + budget)
        except _Overrun:
            break
        keep(plan, "greedy", t0)
        if best_greedy is None or _value(plan) > _value(best_greedy):
            best_greedy, best_trial = plan, (order, prefer)
        by_keys += 1
    build_blocks(n_builds, 1.0)
    assert best is not None
    # then the hill climb: the best sorted order so far, perturbed, kept when it packs better (FREE_WORK)
    climbed = 0
    restarts = min(FREE_RESTARTS, FREE_WORK // max(1, len(boxes)))
    while best_greedy is not None and climbed < restarts and len(boxes) > 1 and fits_budget() and not _complete(best):
        t0 = time.perf_counter()
        order = _perturbed(best_trial[0], rng)
        climbed += 1
        try:
            plan = _greedy(policy, state, boxes, order, best_trial[1], started + budget)
        except _Overrun:
            break
        keep(plan, "greedy", t0)
        if _value(plan) > _value(best_greedy):
            best_greedy, best_trial = plan, (order, best_trial[1])
    return Plan(best.steps, best.unplaced, best.state, by_keys, climbed, n_blocks, n_patterns, n_piloted, n_columns)


def _perturbed(order: Sequence[int], rng: random.Random) -> list[int]:
    """`order` with a few boxes (1 to 1 + n / FREE_SHIFT_SHARE) each moved up to FREE_SHIFT places."""
    out = list(order)
    for _ in range(1 + rng.randrange(1 + len(out) // FREE_SHIFT_SHARE)):
        i = rng.randrange(len(out))
        j = min(len(out) - 1, max(0, i + rng.randint(-FREE_SHIFT, FREE_SHIFT)))
        out.insert(j, out.pop(i))
    return out


def _complete(plan: Plan) -> bool:
    """Nothing left to gain: every box placed in as few containers as their volume allows (one type)."""
    if plan.unplaced or not plan.state.uniform:
        return False
    return plan.state.n_open <= -(-int(plan.state.packed_volume.sum()) // plan.state.container.volume)
