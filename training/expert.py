"""PackMan's expert: an offline search over feature_score's top-K that knows the episode's future.

    python -m training.expert --dataset cut --episodes 3 --k 5 --horizon 20    # its own quality

The expert is training data only (it knows the boxes still to come, which serving never does), so it
may be slow. For each of the policy's top-K placements of the box in hand it places that candidate
on a copy of the state, rolls the policy out over the next `horizon` boxes of the episode (a box that
fits nowhere is skipped; with `stop_at_first_unplaced` the roll-out ends there, as the episode
would), and takes the candidate whose roll-out ends best.

Value of a roll-out (decided here; service.planning's look-ahead compares placed volume, then open
containers, which on the cut set almost never differ within a few boxes, so that planner gains
nothing there): placed volume minus the volume trapped under the top views of the open containers
(`trapped_volume`). Under the heightmap rule a box never goes below the top view, so every trapped
cell is lost for good; it is the dense, monotone part of "fewer containers, fuller ones". Ties go
to the better-ranked candidate. The expert's action is always one of the top-K, so it is exactly
what a K-candidate Q-network can imitate.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from service.engine import Box, InvalidInput, Placement, ShipmentState, Support, warm_up
from service.engine.shipment import WEIGHTLESS
from service.policies import FeatureScore

from .datasets import Episode

DEFAULT_HORIZON = 40
"""Boxes each candidate's roll-out places (cost ~ K x horizon decisions per step)."""
DEFAULT_EXPERT_K = 5
"""Candidates the expert rolls out (the first ones of the policy's top-K; the rest are never better
in practice and cost as much)."""


def trapped_volume(state: ShipmentState) -> int:
    """Cells under the open containers' top views that no box fills (lost for good)."""
    n = state.n_open
    if n == 0:
        return 0
    return int(state.heights[:n].sum(dtype=np.int64)) - int(state.packed_volume[:n].sum())


def rollout_value(
    policy: FeatureScore, state: ShipmentState, boxes: Sequence[Box], stop_at_first_unplaced: bool
) -> int:
    """Place `boxes` in turn with the policy on `state` (changed: pass a copy); placed - trapped volume."""
    for box in boxes:
        try:
            p = policy.choose(state, box)
        except InvalidInput:
            p = None
        if p is None:
            if stop_at_first_unplaced:
                break
            continue
        state.place(p, box)
    return state_value(state)


def state_value(state: ShipmentState) -> int:
    """Packed volume weighted by how early its container is (container c of C counts C - c times),
    minus the trapped volume: with one container, placed minus trapped volume."""
    n = state.n_open
    weights = np.arange(state.max_containers, state.max_containers - n, -1, dtype=np.int64)
    return int((state.packed_volume[:n] * weights).sum()) - trapped_volume(state)


@dataclass
class Expert:
    """Chooses among `candidates` (the policy's ranking of the box in hand) by roll-outs of the future."""

    policy: FeatureScore
    k: int = DEFAULT_EXPERT_K
    horizon: int = DEFAULT_HORIZON

    def choose_index(
        self,
        state: ShipmentState,
        candidates: Sequence[Placement],
        future: Sequence[Box],
        stop_at_first_unplaced: bool = False,
        box: Box = WEIGHTLESS,
    ) -> int:
        """Index into `candidates` of the expert's choice (0 with one candidate or no future); `box`: the
        box the candidates place, for its weight."""
        if len(candidates) <= 1 or not future or self.horizon <= 0:
            return 0
        boxes = future[: self.horizon]
        best, best_value = 0, None
        for i, p in enumerate(candidates[: self.k]):
            trial = state.copy()
            trial.place(p, box)
            value = rollout_value(self.policy, trial, boxes, stop_at_first_unplaced)
            if best_value is None or value > best_value:
                best, best_value = i, value
        return best


def expert_episode(
    expert: Expert, episode: Episode, support: Support | str = Support.CORNERS, k: int = 10
) -> ShipmentState:
    """The expert plays a whole episode (its choice among the policy's top-k); the final state."""
    state = ShipmentState(episode.container, episode.max_containers, support)
    boxes = episode.boxes
    for n, box in enumerate(boxes):
        try:
            cands = expert.policy.rank(state, box, k)
        except InvalidInput:
            cands = []
        if not cands:
            if episode.stop_at_first_unplaced:
                break
            continue
        i = expert.choose_index(state, cands, boxes[n + 1 :], episode.stop_at_first_unplaced, box)
        state.place(cands[i], box)
    return state


def _policy_episode(policy: FeatureScore, episode: Episode, support: Support | str) -> ShipmentState:
    return expert_episode(Expert(policy, k=1, horizon=0), episode, support, k=1)


def main(argv: list[str] | None = None) -> int:
    from .mix import mix_episode, validation_mix

    parser = argparse.ArgumentParser(prog="python -m training.expert", description=__doc__.split("\n\n")[0])
    parser.add_argument("--dataset", default="cut", help="a training.mix kind, or 'mix' for all of them in turn")
    parser.add_argument("--episodes", type=int, default=3, help="validation episodes (their seeds: training.mix)")
    parser.add_argument("--k", type=int, default=DEFAULT_EXPERT_K)
    parser.add_argument("--horizon", type=int, default=DEFAULT_HORIZON)
    ns = parser.parse_args(argv)
    warm_up()
    policy = FeatureScore()
    expert = Expert(policy, ns.k, ns.horizon)
    items = validation_mix(ns.episodes, None if ns.dataset == "mix" else ns.dataset)
    rows = []
    for item in items:
        ep, support = mix_episode(item)
        t0 = time.perf_counter()
        base = _policy_episode(policy, ep, support)
        t1 = time.perf_counter()
        ex = expert_episode(expert, ep, support)
        t2 = time.perf_counter()
        row = {
            "episode": ep.name, "kind": item.kind, "optimum": ep.optimum,
            "policy_containers": base.containers_used, "policy_fill": round(base.fill, 4),
            "expert_containers": ex.containers_used, "expert_fill": round(ex.fill, 4),
            "policy_s": round(t1 - t0, 1), "expert_s": round(t2 - t1, 1),
        }
        rows.append(row)
        print(json.dumps(row), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
