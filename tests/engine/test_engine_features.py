"""The scale-free placement terms (kernels.FEATURES) on a small heightmap worked out by hand, their
scale invariance, and the reference policies' keys (dbl, hm) on hand cases."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from service.engine import Box, ContainerSpec, Placement, ShipmentState, kernels
from service.policies import DeepestBottomLeft, HeightmapMinimisation, WallE
from service.policies.walle import FREE_ALPHAS

# x = 0..3 down, y = 0..3 across (the engine's [x, y] indexing)
MAP_A = np.array(
    [
        [2, 2, 0, 1],
        [3, 1, 1, 0],
        [0, 1, 1, 4],
        [2, 0, 0, 2],
    ],
    dtype=np.int32,
)


def features(
    hm: np.ndarray, c: int, x: int, y: int, z: int, dx: int, dy: int, dz: int, height: int
) -> dict[str, float]:
    out = np.empty(kernels.N_FEATURES, dtype=np.float64)
    kernels.placement_features(hm, c, x, y, z, dx, dy, dz, height, out)
    return dict(zip(kernels.FEATURES, out.tolist(), strict=True))


def test_features_of_a_box_in_the_middle() -> None:
    # 2 x 2 x 2 box at (1, 1), z = 1, top 3, H = 5, L = W = 4, container 0.
    # ring (8 cells, no wall): x=0: 2, 0; x=3: 0, 0; y=0: 3, 0; y=3: 0, 4
    #   G_var = 1+3+3+3+0+3+3+1 = 17 -> 17 / (8 * 5); G_high = 1 (the 4) -> 1/8; G_flush = 1 (the 3) -> 1/8
    # contact: ring cells above z = 1: 2 -> min(2,3)-1 = 1, 3 -> 2, 4 -> 2: 5 of 2*(2+2)*2 = 16
    # footprint 1, 1, 1, 1: no void, all four cells at z
    f = features(MAP_A, 0, 1, 1, 1, 2, 2, 2, 5)
    assert f == pytest.approx(
        {
            "g_var": 17 / 40, "g_high": 1 / 8, "g_flush": 1 / 8, "ij": 2 / 8, "z": 1 / 5, "top": 3 / 5,
            "x": 1 / 4, "y": 1 / 4, "void": 0.0, "contact": 5 / 16, "support": 1.0, "dz": 2 / 5,
            "upright": 0.0, "across": 1 / 2,  # a cube stands no way up; its footprint is square
        },
        abs=1e-15,
    )


def test_features_against_a_wall_and_over_a_void() -> None:
    # 2 x 2 x 1 box at (2, 1) of container 1, H = 5: the footprint holds 1, 1 / 0, 0 -> z = 1, a void
    # of 4*1 - 2 = 2 cells (of 2*2*5), two of four cells at z. The x = 4 side is the wall (2 x 1).
    # ring: x=1 (y=1,2): 1, 1; y=0 (x=2,3): 0, 2; y=3 (x=2,3): 4, 2 -> 6 cells against top 2:
    #   G_var = 1+1+2+0+2+0 = 6 -> 6/30; G_high = 1 (the 4); G_flush = 2 (the two 2s)
    # contact: wall 2, plus each ring cell above z = 1 up to the top: the 2, the 4, the 2 -> 1 each: 5 of 8
    f = features(MAP_A, 1, 2, 1, 1, 2, 2, 1, 5)
    assert f == pytest.approx(
        {
            "g_var": 6 / 30, "g_high": 1 / 6, "g_flush": 2 / 6, "ij": (4 + 2 + 1) / 8, "z": 1 / 5, "top": 2 / 5,
            "x": 2 / 4, "y": 1 / 4, "void": 2 / 20, "contact": 5 / 8, "support": 2 / 4, "dz": 1 / 5,
            "upright": 0.0, "across": 1 / 2,  # lying flat: its shortest side is vertical
        },
        abs=1e-15,
    )


def test_orientation_terms_of_a_box_on_its_side() -> None:
    # a 1 x 3 x 2 box (sides 1, 2, 3) standing on its 1 x 3 face: dz = 2 is halfway from the shortest
    # side (1) to the longest (3); its footprint runs 3 of 4 side cells along y
    f = features(np.zeros((4, 4), dtype=np.int32), 0, 0, 0, 0, 1, 3, 2, 5)
    assert f["upright"] == pytest.approx(1 / 2)
    assert f["across"] == pytest.approx(3 / 4)
    on_end = features(np.zeros((4, 4), dtype=np.int32), 0, 0, 0, 0, 1, 2, 3, 5)
    assert on_end["upright"] == pytest.approx(1.0)


@settings(max_examples=60, deadline=None)
@given(
    data=st.data(),
    scale=st.integers(2, 4),
)
def test_features_are_scale_free(data: st.DataObject, scale: int) -> None:
    # scaling the container, the heightmap and the box by k changes none of the terms
    length, width, height = (data.draw(st.integers(2, 6)) for _ in range(3))
    hm = np.array(data.draw(st.lists(st.integers(0, height - 1), min_size=length * width, max_size=length * width)),
                  dtype=np.int32).reshape(length, width)
    dx, dy = data.draw(st.integers(1, length)), data.draw(st.integers(1, width))
    x, y = data.draw(st.integers(0, length - dx)), data.draw(st.integers(0, width - dy))
    z = int(hm[x : x + dx, y : y + dy].max())
    dz = data.draw(st.integers(1, height))
    c = data.draw(st.integers(0, 3))
    big = np.kron(hm, np.ones((scale, scale), dtype=np.int32)) * scale
    small_f = features(hm, c, x, y, z, dx, dy, dz, height)
    big_f = features(big, c, scale * x, scale * y, scale * z, scale * dx, scale * dy, scale * dz, scale * height)
    assert big_f == small_f  # exact: every term is a ratio of the same rationals


def test_free_walle_weighs_the_seeds_terms() -> None:
    # WallE in free units: S = -a1 g_var + a2 g_high + a3 g_flush - a4 ij - a5 z on the scale-free terms
    f = features(MAP_A, 0, 1, 1, 1, 2, 2, 2, 5)
    a1, a2, a3, a4, a5 = FREE_ALPHAS
    expected = -a1 * f["g_var"] + a2 * f["g_high"] + a3 * f["g_flush"] - a4 * f["ij"] - a5 * f["z"]
    weights = np.array(WallE().score_weights)
    scratch = np.empty(kernels.N_FEATURES)
    got = kernels.candidate_score(MAP_A, 0, 1, 1, 1, 2, 2, 2, 5, kernels.SCORE_FEATURES, weights, scratch)
    assert got == pytest.approx(expected, abs=1e-12)


def test_dbl_takes_the_lowest_level_then_x_then_y() -> None:
    # 4 x 4 x 4; a 2 x 4 x 1 slab at x = 0 leaves the floor only at x >= 2: the unit cube goes to
    # (2, 0), level 0, although (0, 0) has the lower x (at level 1)
    state = ShipmentState(ContainerSpec(4, 4, 4), 2, "corners")
    state.place(Placement(0, 0, 0, 0, 2, 4, 1))
    p = DeepestBottomLeft().choose(state, Box(1, 1, 1))
    assert p is not None and (p.container, p.x, p.y, p.z) == (0, 2, 0, 0)


def test_hm_prefers_the_placement_that_traps_no_void() -> None:
    # 4 x 4 x 4, support none: a 1 x 4 x 2 wall at x = 1. A 2 x 1 x 1 box (this side up) at (0, 0)
    # along x would rest on the wall at z = 2 over the empty column x = 0: it adds 2*1*3 - 2 = 4
    # to the top view's sum; lying along y at (0, 0) (1 x 2) on the floor it adds 2, the least.
    state = ShipmentState(ContainerSpec(4, 4, 4), 1, "none")
    state.place(Placement(0, 1, 0, 0, 1, 4, 2))
    p = HeightmapMinimisation().choose(state, Box(2, 1, 1, frozenset({"height"})))
    assert p is not None and (p.x, p.y, p.z, p.dx, p.dy) == (0, 0, 0, 1, 2)


def _direct_counts(hm: np.ndarray, dx: int, dy: int) -> np.ndarray:
    nx, ny = hm.shape[0] - dx + 1, hm.shape[1] - dy + 1
    out = np.empty((nx, ny), dtype=np.int32)
    for x in range(nx):
        for y in range(ny):
            window = hm[x : x + dx, y : y + dy]
            out[x, y] = int((window == window.max()).sum())
    return out


@given(data=st.data())
def test_max_counts_counts_each_windows_highest_cells(data: st.DataObject) -> None:
    length, width = data.draw(st.integers(1, 9)), data.draw(st.integers(1, 9))
    hm = np.array(data.draw(st.lists(st.integers(0, 3), min_size=length * width, max_size=length * width)),
                  dtype=np.int32).reshape(length, width)
    dx, dy = data.draw(st.integers(1, length)), data.draw(st.integers(1, width))
    assert np.array_equal(kernels.max_counts(hm, dx, dy), _direct_counts(hm, dx, dy))


def _walked_ranking(hm: np.ndarray, ext: np.ndarray, height: int, support: int, weights: np.ndarray, k: int
                    ) -> list[tuple[float, int, int, int, int]]:
    """Every feasible anchor scored by walking its footprint (candidate_score), best first by the kernels'
    key (-score, x, y, o): what rank_cells must return whichever way it sums the footprints."""
    scratch = np.empty(kernels.N_FEATURES)
    rows = []
    for o, (dx, dy, dz) in enumerate(ext.tolist()):
        levels = kernels.level_map(hm, dx, dy, dz, height, support)
        for x, y in zip(*np.nonzero(levels >= 0), strict=True):
            z = int(levels[x, y])
            s = kernels.candidate_score(hm, 0, int(x), int(y), z, dx, dy, dz, height, kernels.SCORE_FEATURES,
                                        weights, scratch)
            rows.append((s, int(x), int(y), z, o))
    rows.sort(key=lambda r: (-r[0], r[1], r[2], r[4]))
    return rows[:k]


@settings(max_examples=60, deadline=None)
@given(data=st.data(), support=st.sampled_from([kernels.NONE, kernels.CORNERS, kernels.FULL]))
def test_rank_cells_scores_as_a_walk_of_each_footprint(data: st.DataObject, support: int) -> None:
    """Floors of a few flat blocks, where most anchors are feasible and rank_cells sums the footprints
    from window maps (kernels.max_counts and a summed-area table): the same top-k, score for score."""
    spec = ContainerSpec(30, 20, 30)
    state = ShipmentState(spec, max_containers=1, support="none")
    for _ in range(data.draw(st.integers(0, 4))):
        dx, dy, dz = data.draw(st.integers(2, 12)), data.draw(st.integers(2, 10)), data.draw(st.integers(1, 4))
        x, y = data.draw(st.integers(0, spec.length - dx)), data.draw(st.integers(0, spec.width - dy))
        z = kernels.rest_level(state.heights[0], x, y, dx, dy, dz, spec.height, kernels.NONE)
        if z >= 0:
            state.place(Placement(0, x, y, z, dx, dy, dz))
    box = Box(data.draw(st.integers(3, 10)), data.draw(st.integers(3, 8)), data.draw(st.integers(1, 10)))
    ext, _ = box.fitting_extents(spec)
    weights = np.array(data.draw(st.lists(st.floats(-2, 2), min_size=kernels.N_FEATURES,
                                          max_size=kernels.N_FEATURES)))
    k = 12
    out_s, out_i = np.empty(k), np.empty((k, 5), dtype=np.int64)
    skip, seen = np.zeros(1, dtype=np.uint8), np.zeros(1, dtype=np.uint8)
    n = kernels.rank_cells(state.heights, 0, 1, spec.height, ext, support, kernels.SCORE_FEATURES, weights, False,
                           k, k, out_s, out_i, state.limits(box), skip, seen)
    got = [(float(out_s[t]), *(int(v) for v in out_i[t, 1:5])) for t in range(n)]
    assert got == _walked_ranking(state.heights[0], ext, spec.height, support, weights, k)


@given(data=st.data(), support=st.sampled_from([kernels.NONE, kernels.CORNERS, kernels.FULL]))
def test_feasible_anchors_lists_the_level_maps_feasible_anchors(data: st.DataObject, support: int) -> None:
    length, width, height = data.draw(st.integers(1, 9)), data.draw(st.integers(1, 9)), data.draw(st.integers(1, 6))
    hm = np.array(data.draw(st.lists(st.integers(0, height), min_size=length * width, max_size=length * width)),
                  dtype=np.int32).reshape(length, width)
    dx, dy, dz = data.draw(st.integers(1, length)), data.draw(st.integers(1, width)), data.draw(st.integers(1, 6))
    buf = np.empty((length * width, 3), dtype=np.int32)
    n = kernels.feasible_anchors(hm, dx, dy, dz, height, support, buf)
    levels = kernels.level_map(hm, dx, dy, dz, height, support)
    xs, ys = np.nonzero(levels >= 0)  # x-major, as the ranking scans
    assert buf[:n].tolist() == [[int(x), int(y), int(levels[x, y])] for x, y in zip(xs, ys, strict=True)]
    assert kernels.counted_levels(hm, dx, dy, dz, height, support)[1] == len(xs)
