"""Planners: decisions that see more than the box in hand, as pure functions over (state, policy, boxes).

Every function here reads the state it is given and never changes it (roll-outs run on
`ShipmentState.copy()`); the caller applies the answer. The Packer (service/packing) serves them and
training.evaluate measures them, so both run exactly this code.

- `lookahead`: the box in hand, knowing the next boxes (a conveyor).
- `pick`: which of the buffered boxes to place now, and where (a robot cell's reach).
- `plan_given` / `plan_free`: a whole order, in the listed sequence or in one the planner chooses.
- `warm_up`: compiles the block builder's kernels (the app's start-up and the image build).

Each uses the policy's own ranking: `policy.rank(state, box, k)` where the policy has it (walle,
walle_seed, feature_score), else `policy.choose` alone (the scan baselines and packman: a planner
then has one candidate per box; packman's ranking goes through its model, one call per candidate set).
"""

from __future__ import annotations

from .blocks import warm_up
from .planners import (
    LOOKAHEAD_DEPTH,
    LOOKAHEAD_K,
    ORDER_FREE_SECONDS,
    ORDER_GIVEN_SECONDS,
    Pick,
    Plan,
    candidates,
    lookahead,
    pick,
    plan_free,
    plan_given,
)

__all__ = [
    "LOOKAHEAD_DEPTH",
    "LOOKAHEAD_K",
    "ORDER_FREE_SECONDS",
    "ORDER_GIVEN_SECONDS",
    "Pick",
    "Plan",
    "candidates",
    "lookahead",
    "pick",
    "plan_free",
    "plan_given",
    "warm_up",
]
