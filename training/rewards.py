"""PackMan's rewards: the step reward (seed eq. 2) and the terminal reward (eq. 3).

    r_t = b1 * v_box / (T*L*B*H) - b2 * (h_max - h_min) / H - b3 * f_new_edges + b4 * S_norm
    zeta = V_packed / (T*L*B*H) - tau,   step t of T steps gets + rho^(T - t) * zeta

Definitions where the seed is silent:

- T is the number of containers used after the step's placement; L, B, H the container's sides.
- h_max - h_min: the highest and the lowest column over all open containers after the placement.
- f_new_edges: a "height edge" is a unit edge between two edge-adjacent cells of the same container
  whose heights differ (container walls never count). Over the unit edges with at least one cell in
  the footprint (the interior edges and the border edges to the ring of cells around it),
  f_new_edges = (edges after placing - edges before placing) / (2 * (dx + dy)): the net number of
  height edges the box creates, per unit of its footprint perimeter. It is negative when the box
  removes steps (e.g. fills a hole flush with its surroundings), so it rewards flush placements.
- S_norm: WallE's stability score of the chosen placement divided by H * 2 * (dx + dy): the
  feature's own function, service.policies.features.stability_norm.
- tau: the mean fill of the past training episodes (kept by the trainer, `RunningMean`); before
  the first episode it is `tau_init`.
- propagation: the terminal reward is added to every step of the episode, the last step (t = T)
  getting zeta itself and step t getting rho^(T - t) * zeta (`propagate_terminal`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from service.engine import Placement, ShipmentState
from service.policies.features import stability_norm


@dataclass(frozen=True)
class RewardWeights:
    beta1: float = 1.0
    """Weight of the box-volume term v_box / (T*L*B*H)."""
    beta2: float = 0.002
    """Weight of the height-spread penalty (h_max - h_min) / H."""
    beta3: float = 0.01
    """Weight of the new-height-edges penalty f_new_edges."""
    beta4: float = 0.01
    """Weight of the normalised stability score S_norm."""
    rho: float = 0.99
    """Discount with which the terminal reward is propagated back through the episode."""


def _edge_count(hm: np.ndarray) -> int:
    """Height edges inside a 2D block of columns (adjacent cells with different heights)."""
    return int(np.count_nonzero(hm[1:, :] != hm[:-1, :]) + np.count_nonzero(hm[:, 1:] != hm[:, :-1]))


def f_new_edges(before: np.ndarray, p: Placement) -> float:
    """Net height edges created by placing p on the heightmap `before` (L, W), per perimeter unit."""
    length, width = before.shape
    x0, y0 = max(p.x - 1, 0), max(p.y - 1, 0)
    x1, y1 = min(p.x + p.dx + 1, length), min(p.y + p.dy + 1, width)
    window = before[x0:x1, y0:y1]
    after = window.copy()
    after[p.x - x0 : p.x - x0 + p.dx, p.y - y0 : p.y - y0 + p.dy] = p.z + p.dz
    # edges of the window that touch no footprint cell: those between two ring cells. They are the
    # same before and after, so counting every edge of the window and differencing cancels them.
    return (_edge_count(after) - _edge_count(window)) / (2 * (p.dx + p.dy))


def height_spread(state: ShipmentState) -> int:
    """h_max - h_min over every column of the open containers (0 with none open)."""
    hs = state.open_heights()
    if hs.size == 0:
        return 0
    return int(hs.max()) - int(hs.min())


def step_reward(before_hm: np.ndarray, state_after: ShipmentState, p: Placement, w: RewardWeights) -> float:
    """Eq. 2 for placement p; `before_hm` is its container's heightmap before placing, state_after the state after."""
    spec = state_after.container
    used = state_after.containers_used
    volume_term = p.volume / (used * spec.volume)
    spread_term = height_spread(state_after) / spec.height
    return (
        w.beta1 * volume_term
        - w.beta2 * spread_term
        - w.beta3 * f_new_edges(before_hm, p)
        + w.beta4 * stability_norm(p, spec.height)
    )


def terminal_reward(state: ShipmentState, tau: float) -> float:
    """Eq. 3: the episode's packing fraction minus tau (0 - tau when no container was opened)."""
    return state.fill - tau


def propagate_terminal(rewards: np.ndarray, zeta: float, rho: float) -> np.ndarray:
    """rewards[t] + rho^(T-1-t) * zeta for t in 0..T-1 (0-based: the last step gets zeta)."""
    n = rewards.shape[0]
    powers = rho ** np.arange(n - 1, -1, -1, dtype=np.float64)
    out: np.ndarray = rewards.astype(np.float64) + zeta * powers
    return out


@dataclass
class RunningMean:
    """tau: the mean of the values added so far, `initial` before the first one."""

    initial: float
    total: float = 0.0
    count: int = 0

    @property
    def value(self) -> float:
        return self.total / self.count if self.count else self.initial

    def add(self, x: float) -> None:
        self.total += x
        self.count += 1
