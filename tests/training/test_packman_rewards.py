"""PackMan's rewards (training/rewards.py): f_new_edges on hand-built top views, the step reward's
terms, the terminal reward and its back-propagation, tau's running mean."""

from __future__ import annotations

import numpy as np
import pytest

from service.engine import ContainerSpec, Placement, ShipmentState
from training.rewards import (
    RewardWeights,
    RunningMean,
    f_new_edges,
    height_spread,
    propagate_terminal,
    stability_norm,
    step_reward,
    terminal_reward,
)


def box_at(x: int, y: int, z: int, dx: int, dy: int, dz: int, score: float | None = None) -> Placement:
    return Placement(0, x, y, z, dx, dy, dz, "lwh", score)


def test_box_in_the_open_creates_its_whole_perimeter() -> None:
    hm = np.zeros((10, 10), dtype=np.int32)
    # a 2 x 3 box in the middle of a flat floor: 2*(2+3) = 10 new border edges, per perimeter 10
    assert f_new_edges(hm, box_at(4, 4, 0, 2, 3, 5)) == pytest.approx(1.0)


def test_walls_do_not_count() -> None:
    hm = np.zeros((10, 10), dtype=np.int32)
    # in the corner only the two inner sides (2 + 3 edges) create steps: 5 / 10
    assert f_new_edges(hm, box_at(0, 0, 0, 2, 3, 5)) == pytest.approx(0.5)
    # a box filling the whole floor creates nothing
    assert f_new_edges(hm, box_at(0, 0, 0, 10, 10, 5)) == 0.0


def test_flush_fill_of_a_hole_removes_edges() -> None:
    hm = np.full((6, 6), 4, dtype=np.int32)
    hm[2:4, 2:4] = 0  # a 2 x 2 hole, 8 edges around it
    # the corners rule needs the corners at z; here the box fills the hole exactly up to the level 4
    assert f_new_edges(hm, box_at(2, 2, 0, 2, 2, 4)) == pytest.approx(-8 / 8)


def test_interior_steps_under_the_box_vanish() -> None:
    hm = np.zeros((6, 6), dtype=np.int32)
    hm[2, 2] = 1  # a one-cell bump inside the footprint: 4 edges
    p = box_at(1, 1, 1, 3, 3, 2)  # rests on the bump (only the no-floating rule looks at it here)
    # before: 4 edges (the bump); after: the 12 border edges of the 3 x 3 footprint
    assert f_new_edges(hm, p) == pytest.approx((12 - 4) / 12)


def test_box_next_to_a_same_height_neighbour_is_partly_flush() -> None:
    hm = np.zeros((6, 6), dtype=np.int32)
    hm[0:2, 0:2] = 3  # a placed 2 x 2 x 3 box: edges along x = 2 and y = 2 (4 edges)
    p = box_at(2, 0, 0, 2, 2, 3)  # its twin next to it, same height
    # before: 2 + 2 edges of the first box, 2 of them between it and the new footprint.
    # after: the shared side has no step (-2), the new box's free sides add 2 (x = 4) + 2 (y = 2)
    assert f_new_edges(hm, p) == pytest.approx((4 - 2) / 8)


def test_step_reward_terms() -> None:
    spec = ContainerSpec(10, 10, 10)
    state = ShipmentState(spec, 4)
    before = np.zeros((10, 10), dtype=np.int32)
    p = Placement(0, 0, 0, 0, 5, 10, 4, "lwh", -20.0)
    state.place(p)
    w = RewardWeights(beta1=1.0, beta2=0.0, beta3=0.0, beta4=0.0)
    assert step_reward(before, state, p, w) == pytest.approx(200 / 1000)
    assert height_spread(state) == 4
    assert step_reward(before, state, p, RewardWeights(0.0, 1.0, 0.0, 0.0)) == pytest.approx(-0.4)
    assert step_reward(before, state, p, RewardWeights(0.0, 0.0, 1.0, 0.0)) == pytest.approx(-10 / 30)
    assert stability_norm(p, 10) == pytest.approx(-20 / (10 * 30))
    assert step_reward(before, state, p, RewardWeights(0.0, 0.0, 0.0, 2.0)) == pytest.approx(2 * -20 / 300)
    # T is the containers used: a second container halves the volume term of a new box
    q = Placement(1, 0, 0, 0, 5, 10, 4, "lwh", 0.0)
    state.place(q)
    assert step_reward(np.zeros((10, 10), dtype=np.int32), state, q, w) == pytest.approx(200 / 2000)


def test_terminal_reward_and_propagation() -> None:
    spec = ContainerSpec(10, 10, 10)
    state = ShipmentState(spec, 2)
    assert terminal_reward(state, 0.3) == pytest.approx(-0.3)
    state.place(Placement(0, 0, 0, 0, 10, 10, 5, "lwh"))
    assert terminal_reward(state, 0.3) == pytest.approx(0.2)
    rewards = np.array([1.0, 2.0, 3.0])
    out = propagate_terminal(rewards, 0.5, 0.9)
    np.testing.assert_allclose(out, [1.0 + 0.5 * 0.81, 2.0 + 0.5 * 0.9, 3.0 + 0.5])


def test_running_mean() -> None:
    tau = RunningMean(0.7)
    assert tau.value == 0.7
    tau.add(0.5)
    tau.add(0.6)
    assert tau.value == pytest.approx(0.55)
