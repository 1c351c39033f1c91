"""The stability score's terms on small heightmaps worked out by hand.

Heightmaps are written as nested lists indexed [x][y] (one inner list per x), like the engine's
(L, W) arrays. The ring is the cells sharing an edge with the footprint, inside the container
(no diagonal corner cells, walls contribute nothing); G_var sums |h - top| over it, G_high
counts cells above top, G_flush cells at top, with top = z + dz.
"""

from __future__ import annotations

import numpy as np
import pytest

from service.engine import kernels
from service.policies import DEFAULT_ALPHAS

ALPHAS = np.array(DEFAULT_ALPHAS, dtype=np.float64)


def hm(rows: list[list[int]]) -> np.ndarray:
    return np.array(rows, dtype=np.int32)


# x = 0..3 down, y = 0..3 across
MAP_A = hm(
    [
        [2, 2, 0, 1],
        [3, 1, 1, 0],
        [0, 1, 1, 4],
        [2, 0, 0, 2],
    ]
)
"""A 2 x 2 box at (1, 1) rests on the four 1s at z = 1; with dz = 2 its top is 3."""


def test_terms_on_a_mixed_ring() -> None:
    # ring of footprint [1,3) x [1,3):
    #   x=0 (y=1,2): 2, 0    x=3 (y=1,2): 0, 0    y=0 (x=1,2): 3, 0    y=3 (x=1,2): 0, 4
    # against top 3: |2-3| + |0-3| + |0-3| + |0-3| + |3-3| + |0-3| + |0-3| + |4-3| = 1+3+3+3+0+3+3+1 = 17
    # above 3: the 4 -> G_high = 1; at 3: the 3 -> G_flush = 1
    # (the diagonal cells 2, 1, 2, 2 at (0,0), (0,3), (3,0), (3,3) are not in the ring)
    assert kernels.score_terms(MAP_A, 1, 1, 2, 2, 3) == (17, 1, 1)


def test_stability_score_with_the_seeds_weights() -> None:
    # S = -0.75*17 + 1*1 + 1*1 - 0.01*(0*4 + 1 + 1) - 1*1 = -12.75 + 2 - 0.02 - 1 = -11.77
    s = kernels.stability_score(MAP_A, 0, 1, 1, 1, 2, 2, 2, ALPHAS)
    assert s == pytest.approx(-11.77, abs=1e-12)


def test_i_plus_j_runs_across_lined_up_containers() -> None:
    # container 2 of length 4 starts at x = 2*4 = 8: i + j = 8 + 1 + 1 = 10
    # S = -12.75 + 2 - 0.01*10 - 1 = -11.85
    assert kernels.stability_score(MAP_A, 2, 1, 1, 1, 2, 2, 2, ALPHAS) == pytest.approx(-11.85, abs=1e-12)
    only_ij = np.array([0, 0, 0, 1, 0], dtype=np.float64)
    # a 5 x 3 container: container 3, anchor (2, 1) -> -(3*5 + 2 + 1) = -18
    assert kernels.stability_score(np.zeros((5, 3), np.int32), 3, 2, 1, 0, 1, 1, 1, only_ij) == -18.0


def test_h_is_the_resting_level_of_the_box_bottom() -> None:
    only_h = np.array([0, 0, 0, 0, 1], dtype=np.float64)
    # the box on MAP_A rests at z = 1 (its top is 3): the h term is -1, not -3
    assert kernels.stability_score(MAP_A, 0, 1, 1, 1, 2, 2, 2, only_h) == -1.0
    tall = hm([[7, 7], [7, 7]])
    assert kernels.stability_score(tall, 0, 0, 0, 7, 2, 2, 1, only_h) == -7.0


def test_each_weight_scales_its_own_term() -> None:
    # terms (17, 1, 1), i + j = 2, h = 1 on MAP_A
    for weights, expected in [
        ((1, 0, 0, 0, 0), -17.0),
        ((0, 1, 0, 0, 0), 1.0),
        ((0, 0, 1, 0, 0), 1.0),
        ((0, 0, 0, 1, 0), -2.0),
        ((0, 0, 0, 0, 1), -1.0),
        ((2, 3, 5, 7, 11), -2 * 17 + 3 * 1 + 5 * 1 - 7 * 2 - 11 * 1),  # = -51
    ]:
        alphas = np.array(weights, dtype=np.float64)
        assert kernels.stability_score(MAP_A, 0, 1, 1, 1, 2, 2, 2, alphas) == expected


def test_walls_do_not_contribute() -> None:
    empty = np.zeros((3, 3), dtype=np.int32)
    # the box fills the whole floor: every neighbour is a wall
    assert kernels.score_terms(empty, 0, 0, 3, 3, 1) == (0, 0, 0)
    # 2 x 1 box in the (0, 0) corner, top 1: ring = (2, 0) on the right, (0, 1), (1, 1) behind:
    # 3 cells at 0 -> G_var = 3*1; the walls at x = -1 and y = -1 add nothing (neither high nor flush)
    assert kernels.score_terms(empty, 0, 0, 2, 1, 1) == (3, 0, 0)
    # 2 x 1 box in the far corner, footprint x = 1..2, y = 2: ring = (0, 2) left, (1, 1), (2, 1) in front
    assert kernels.score_terms(empty, 1, 2, 2, 1, 1) == (3, 0, 0)


def test_flush_ring_without_diagonals() -> None:
    well = hm([[2, 2, 2], [2, 0, 2], [2, 2, 2]])
    # a 1 x 1 x 2 box in the well: its four edge neighbours are at its top 2 -> G_flush = 4
    # (with the diagonal cells it would be 8)
    assert kernels.score_terms(well, 1, 1, 1, 1, 2) == (0, 0, 4)
    # S = 0 + 0 + 4 - 0.01*(1 + 1) - 0 = 3.98
    assert kernels.stability_score(well, 0, 1, 1, 0, 1, 1, 2, ALPHAS) == pytest.approx(3.98, abs=1e-12)
    # the same box one higher (dz = 3): all four neighbours are 1 below the top
    assert kernels.score_terms(well, 1, 1, 1, 1, 3) == (4, 0, 0)
    # and one lower (top 1): all four above -> G_high 4, G_var 4
    assert kernels.score_terms(well, 1, 1, 1, 1, 1) == (4, 4, 0)


def test_long_footprint_ring_counts_side_strips() -> None:
    # 4 x 3 map; a 2 x 1 box at (1, 1) with top 2
    strip = hm(
        [
            [5, 1, 0],
            [9, 0, 2],
            [9, 0, 2],
            [5, 3, 0],
        ]
    )
    # ring: left (0,1) = 1; right (3,1) = 3; front (1,0), (2,0) = 9, 9; behind (1,2), (2,2) = 2, 2
    # G_var = |1-2| + |3-2| + 7 + 7 + 0 + 0 = 16; G_high = 3 (the 3 and both 9s); G_flush = 2
    assert kernels.score_terms(strip, 1, 1, 2, 1, 2) == (16, 3, 2)
