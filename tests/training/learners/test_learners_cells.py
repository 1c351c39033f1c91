"""The learners' cell machinery on tiny deterministic fixtures: WallE's score at every anchor, the
heuristic correction (snap to the best feasible anchor within +-r cells), the target container, the
action encoding, and the seed's handling of infeasible actions (ask again / discard) in PositionEnv and
in a served position policy. Legality is checked by the independent replay checker."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from service.engine import Box, ContainerSpec, Placement, ShipmentState
from service.policies import WallE
from tests.checker import ReplayError, replay
from tests.engine.helpers import as_row
from training.anchors import best_in_window, pooled_view, score_maps, target_container
from training.datasets import Episode
from training.env import PositionEnv, PositionRules, decode_position, encode_position, resolve_cell
from training.learners.common import PositionPolicy

BIN = ContainerSpec(10, 10, 10)


def one_box_state() -> ShipmentState:
    """A 10 x 10 x 10 bin with a 4 x 4 x 4 box in the origin corner."""
    state = ShipmentState(BIN, 1)
    state.place(Placement(0, 0, 0, 0, 4, 4, 4, "lwh"))
    return state


def legal(state: ShipmentState, p: Placement) -> bool:
    try:
        replay((10, 10, 10), [as_row(q) for q in [*state.placements, p]], "corners", state.max_containers)
    except ReplayError:
        return False
    return True


def test_score_maps_mark_exactly_the_legal_anchors_and_agree_with_walle_cells() -> None:
    state = one_box_state()
    box = Box(3, 2, 5)
    maps = score_maps(state, 0, box)
    for o, (dx, dy, dz) in enumerate(maps.ext):
        for x in range(BIN.length):
            for y in range(BIN.width):
                z = int(maps.levels[o, x, y])
                candidate = Placement(0, x, y, max(z, 0), int(dx), int(dy), int(dz))
                if z >= 0:
                    assert legal(state, candidate), (o, x, y)
                    assert np.isfinite(maps.scores[o, x, y])
                else:
                    assert not np.isfinite(maps.scores[o, x, y])
                    # no resting level makes it legal
                    assert not any(legal(state, Placement(0, x, y, h, int(dx), int(dy), int(dz))) for h in range(5))
    best = WallE(search="cells").rank(state, box, 1)[0]
    o = [tuple(r) for r in maps.ext.tolist()].index((best.dx, best.dy, best.dz))
    assert maps.scores[o, best.x, best.y] == pytest.approx(best.score, rel=1e-6)
    assert maps.scores.max() == pytest.approx(best.score, rel=1e-6)


def test_snap_moves_an_infeasible_cell_to_the_best_anchor_in_the_window() -> None:
    state = one_box_state()
    box = Box(3, 3, 3, frozenset({"height"}))  # one orientation up to the swap, which is the same extent
    # (2, 2): the corners would stand at 4 and 0, infeasible
    assert resolve_cell(state, 0, box, 0, 2, 2, snap=0) == (None, False)
    p, snapped = resolve_cell(state, 0, box, 0, 2, 2, snap=5)
    assert snapped and p is not None and legal(state, p)
    assert abs(p.x - 2) <= 5 and abs(p.y - 2) <= 5
    maps = score_maps(state, 0, box)
    window = maps.scores[:, 0:8, 0:8]  # x, y in [2 - 5, 2 + 5] clipped to the anchors that exist
    assert p.score == pytest.approx(float(window.max()), rel=1e-6)
    # a window holding no feasible anchor: every anchor in x, y in [2, 3] straddles the first box's edge
    assert best_in_window(state, 0, box, 2, 3, 2, 3) is None
    on_top = best_in_window(state, 0, box, 1, 1, 1, 1)  # (1, 1): all four corners on the first box
    assert on_top is not None and (on_top.x, on_top.y, on_top.z) == (1, 1, 4)
    # a feasible cell is kept as given
    kept, snapped = resolve_cell(state, 0, box, 0, 6, 6, snap=5)
    assert not snapped and kept is not None and (kept.x, kept.y, kept.z) == (6, 6, 0)


def test_target_container_fills_in_order() -> None:
    state = ShipmentState(ContainerSpec(4, 4, 4), 2)
    assert target_container(state, Box(4, 4, 4)) == 0  # nothing open: the first container opens
    state.place(Placement(0, 0, 0, 0, 4, 4, 2))
    assert target_container(state, Box(4, 4, 2)) == 0
    assert target_container(state, Box(4, 4, 3)) == 1  # fits no open container: the next one
    state.place(Placement(1, 0, 0, 0, 4, 4, 3))
    assert target_container(state, Box(4, 4, 3)) is None  # none may open


def test_encode_then_decode_gives_the_placement_back() -> None:
    state = one_box_state()
    box = Box(3, 2, 5)
    for p in WallE(search="cells").rank(state, box, 10):
        o, x, y = decode_position(encode_position(p, state, box), state, box)
        ext, _ = state.fitting_extents(box)
        assert (tuple(int(v) for v in ext[o]), x, y) == ((p.dx, p.dy, p.dz), p.x, p.y)


def test_pooled_view_is_torch_adaptive_max_pooling() -> None:
    hm = np.random.default_rng(0).integers(0, 45, size=(80, 45)).astype(np.int32)
    for grid in ((16, 12), (5, 160), (32, 24)):
        expected = torch.nn.functional.adaptive_max_pool2d(torch.from_numpy(hm[None].astype(np.float32)), grid)[0]
        np.testing.assert_allclose(pooled_view(hm, 45, grid), expected.numpy() / 45, rtol=1e-6)


def tiny_episode(stop: bool = False) -> Episode:
    return Episode("tiny", BIN, 1, (Box(4, 4, 4), Box(3, 3, 3), Box(2, 2, 2)), stop_at_first_unplaced=stop)


def test_retry_asks_again_with_the_same_box_then_discards() -> None:
    env = PositionEnv(rules=PositionRules("retry", retries=3), penalty=-0.5)
    env.reset(options={"episode": tiny_episode()})
    assert env.box == Box(4, 4, 4)
    _, reward, done, _, info = env.step_cell(0, 0, 0)
    assert info["feasible"] and reward > 0 and env.box == Box(3, 3, 3)
    for attempt in (1, 2):
        _, reward, done, _, info = env.step_cell(0, 2, 2)  # infeasible: straddles the first box's edge
        assert reward == -0.5 and not info["feasible"] and info["tries"] == attempt and env.box == Box(3, 3, 3)
        assert info["discarded"] == 0
    _, reward, done, _, info = env.step_cell(0, 2, 2)  # the third try: the box is discarded
    assert reward == -0.5 and info["box_discarded"] and info["discarded"] == 1 == info["unplaced"]
    assert env.box == Box(2, 2, 2) and info["tries"] == 0 and not done
    _, reward, done, _, info = env.step_cell(0, 8, 8)
    assert done and info["placed"] == 2
    assert env.state is not None
    replay((10, 10, 10), [as_row(p) for p in env.state.placements], "corners", 1)


def test_discard_drops_the_box_at_once_and_ends_a_pct_episode() -> None:
    env = PositionEnv(rules=PositionRules("discard"), reward="seed")
    env.reset(options={"episode": tiny_episode()})
    _, reward, _, _, _ = env.step_cell(0, 0, 0)
    assert reward == 1.0
    _, reward, done, _, info = env.step_cell(0, 2, 2)
    assert reward == -3.0 and info["box_discarded"] and not done and env.box == Box(2, 2, 2)
    env.reset(options={"episode": tiny_episode(stop=True)})
    env.step_cell(0, 0, 0)
    _, _, done, _, info = env.step_cell(-1, 0, 0)  # "no cell" counts as infeasible
    assert done and info["unplaced"] == 1


def test_snapped_cell_is_placed_and_penalised() -> None:
    env = PositionEnv(rules=PositionRules("discard", snap=5), reward="seed")
    env.reset(options={"episode": tiny_episode()})
    env.step_cell(0, 0, 0)
    _, reward, _, _, info = env.step_cell(0, 2, 2)
    assert info["snapped"] and not info["feasible"] and reward == -3.0 + 1.0
    assert info["placed"] == 2 and info["discarded"] == 0


def test_served_policy_retries_then_discards_or_falls_back() -> None:
    state = one_box_state()
    box = Box(3, 3, 3)
    asked: list[bool] = []

    def stubborn(obs: np.ndarray, explore: bool) -> np.ndarray:
        asked.append(explore)
        return np.array([-1 + 2 * 2 / 7, -1 + 2 * 2 / 7, 0.0], dtype=np.float32)  # always the cell (2, 2)

    policy = PositionPolicy(stubborn, PositionRules("retry", retries=4))
    assert policy.choose(state, box) is None
    assert asked == [False, True, True, True]  # the mean first, then exploratory actions
    assert (policy.tally.tries, policy.tally.discarded, policy.tally.feasible_tries) == (4, 1, 0)
    fallback = PositionPolicy(stubborn, PositionRules("discard"), fallback=True)
    p = fallback.choose(state, box)
    assert p == WallE().choose(state, box) and fallback.tally.fallback == 1
    snapping = PositionPolicy(stubborn, PositionRules("discard", snap=5))
    q = snapping.choose(state, box)
    assert q is not None and legal(state, q) and snapping.tally.snapped == 1
