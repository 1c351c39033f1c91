"""Datasets: determinism by seed, the cut set's exact fill and side range, rs sizes, and the
OR-Library thpack parser against the files and a hand-checked problem."""

from __future__ import annotations

import itertools
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from service.engine import Box, ContainerSpec
from training.datasets import (
    DATA_DIR,
    Episode,
    cut_boxes,
    cut_episodes,
    episodes,
    load_thpack,
    parse_thpack,
    rs_episodes,
    thpack_episodes,
)


def _sides(ep: Episode) -> list[tuple[int, int, int]]:
    return [(b.length, b.width, b.height) for b in ep.boxes]


# -- cut ------------------------------------------------------------------------------------------


def test_cut_is_deterministic_by_seed_and_seeds_differ() -> None:
    a = list(cut_episodes(2, seed=5))
    b = list(cut_episodes(2, seed=5))
    assert [_sides(e) for e in a] == [_sides(e) for e in b]
    c = list(cut_episodes(2, seed=6))
    assert _sides(a[0]) != _sides(c[0])
    assert _sides(a[0]) != _sides(a[1]), "episodes of one seed differ from each other"
    assert [e.name for e in a] == ["cut-5-0", "cut-5-1"]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_cut_fills_exactly_n_containers_with_sides_in_range(seed: int) -> None:
    for ep in cut_episodes(2, seed=seed):
        assert ep.container == ContainerSpec(80, 45, 45)
        assert ep.optimum == 10 and ep.max_containers == 16 and not ep.stop_at_first_unplaced
        assert ep.box_volume == 10 * 80 * 45 * 45
        sides = np.array(_sides(ep))
        assert sides.min() >= 5 and sides.max() <= 25
        assert all(b.vertical == frozenset({"length", "width", "height"}) for b in ep.boxes)


def test_cut_with_other_parameters() -> None:
    container = ContainerSpec(30, 20, 4)  # height 4 is below min_side: that side stays uncut
    ep = next(cut_episodes(1, seed=3, n_containers=3, container=container, max_containers=5, min_side=3, max_side=7))
    assert ep.optimum == 3 and ep.max_containers == 5
    assert ep.box_volume == 3 * container.volume
    for length, width, height in _sides(ep):
        assert 3 <= length <= 7 and 3 <= width <= 7
        assert height == 4


def test_cut_refuses_a_side_range_it_cannot_honour() -> None:
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="max_side >= 2 \\* min_side - 1"):
        cut_boxes(rng, ContainerSpec(10, 10, 10), 1, min_side=5, max_side=8)
    with pytest.raises(ValueError):
        cut_boxes(rng, ContainerSpec(10, 10, 10), 1, min_side=0, max_side=8)


# -- rs -------------------------------------------------------------------------------------------


def test_rs_sizes_and_protocol() -> None:
    eps = list(rs_episodes(3, seed=4))
    for ep in eps:
        assert ep.container == ContainerSpec(10, 10, 10)
        assert ep.max_containers == 1 and ep.stop_at_first_unplaced and ep.optimum is None
        assert len(ep.boxes) == 200
        sides = np.array(_sides(ep))
        assert sides.min() >= 1 and sides.max() <= 5
        assert set(np.unique(sides)) == {1, 2, 3, 4, 5}  # 600 draws cover every size
    assert [_sides(e) for e in eps] == [_sides(e) for e in rs_episodes(3, seed=4)]
    assert _sides(eps[0]) != _sides(next(rs_episodes(1, seed=5)))
    assert _sides(eps[0]) != _sides(eps[1])


# -- thpack ---------------------------------------------------------------------------------------


@pytest.mark.parametrize(("file", "count"), [(1, 100), (2, 100), (3, 100), (4, 100), (5, 100), (6, 100),
                                             (7, 100), (8, 15), (9, 47)])
def test_thpack_problem_counts(file: int, count: int) -> None:
    problems = load_thpack(file)
    assert len(problems) == count
    assert [p.number for p in problems] == list(range(1, count + 1))
    assert all(p.file == file for p in problems)


@pytest.mark.parametrize(("file", "types"), [(1, 3), (2, 5), (3, 8), (4, 10), (5, 12), (6, 15), (7, 20)])
def test_br_files_have_the_published_container_and_type_count(file: int, types: int) -> None:
    for p in load_thpack(file):
        assert p.container == ContainerSpec(587, 233, 220)
        assert len(p.box_types) == types


def test_thpack1_problem1_by_hand() -> None:
    # from thpack1.txt:   1 2502505 / 587 233 220 / 3 /
    #   1 108 0  76 0 30 1 40    -> 108 x 76 x 30, only height may point up, 40 boxes
    #   2 110 0  43 1 25 1 33    -> width or height up, 33 boxes
    #   3  92 1  81 1 55 1 39    -> any side up, 39 boxes
    p = load_thpack(1)[0]
    assert p.number == 1 and p.container == ContainerSpec(587, 233, 220)
    assert p.box_types == (
        (Box(108, 76, 30, frozenset({"height"})), 40),
        (Box(110, 43, 25, frozenset({"width", "height"})), 33),
        (Box(92, 81, 55, frozenset({"length", "width", "height"})), 39),
    )
    ep = next(thpack_episodes(1, problems=1, seed=0))
    assert len(ep.boxes) == 112
    assert ep.max_containers == 1 and not ep.stop_at_first_unplaced and ep.optimum is None
    assert Counter(ep.boxes) == Counter({p.box_types[0][0]: 40, p.box_types[1][0]: 33, p.box_types[2][0]: 39})
    assert len(ep.boxes[0].orientations) in (2, 4, 6)


def test_thpack9_problem1_by_hand() -> None:
    # from thpack9.txt: 1 / 10 6 16 / 2 / 1 2 1 6 1 8 1 20 / 2 8 1 4 1 10 1 50  (no seed line)
    p = load_thpack(9)[0]
    assert p.container == ContainerSpec(10, 6, 16)
    assert p.box_types == ((Box(2, 6, 8), 20), (Box(8, 4, 10), 50))
    ep = next(thpack_episodes(9, problems=1))
    assert len(ep.boxes) == 70 and ep.max_containers == 64


def test_thpack_order_is_seeded() -> None:
    a = [e.boxes for e in thpack_episodes(1, problems=2, seed=1)]
    assert a == [e.boxes for e in thpack_episodes(1, problems=2, seed=1)]
    b = [e.boxes for e in thpack_episodes(1, problems=2, seed=2)]
    assert a[0] != b[0] and Counter(a[0]) == Counter(b[0])  # same boxes, another order


def test_thpack_vertical_flags_are_what_the_file_says() -> None:
    # every problem in every file: the parsed boxes' vertical sets re-encoded as 0/1 flags
    # reproduce the numbers in the file token by token
    for file in range(1, 10):
        tokens = (DATA_DIR / f"thpack{file}.txt").read_text().split()
        problems = load_thpack(file)
        rebuilt = [str(len(problems))]
        for p in problems:
            rebuilt.append(str(p.number))
            if file <= 7:
                rebuilt.append(tokens[len(rebuilt)])  # the generator seed, not kept by the parser
            rebuilt += [str(v) for v in (p.container.length, p.container.width, p.container.height)]
            rebuilt.append(str(len(p.box_types)))
            for i, (box, q) in enumerate(p.box_types, start=1):
                rebuilt.append(str(i))
                for side, value in (("length", box.length), ("width", box.width), ("height", box.height)):
                    rebuilt += [str(value), "1" if side in box.vertical else "0"]
                rebuilt.append(str(q))
        assert rebuilt == tokens, f"thpack{file}"


def test_parse_thpack_on_a_small_text(tmp_path: Path) -> None:
    text = "1\n 7\n 10 9 8\n 2\n 1 3 1 2 0 1 0 4\n 2 5 1 5 1 5 1 1\n"
    (p,) = parse_thpack(text, with_seed=False)
    assert p.number == 7 and p.container == ContainerSpec(10, 9, 8)
    assert p.box_types == ((Box(3, 2, 1, frozenset({"length"})), 4), (Box(5, 5, 5), 1))
    (tmp_path / "thpack9.txt").write_text(text)
    ep = next(thpack_episodes(9, data_dir=tmp_path))
    assert ep.name == "thpack9-7" and len(ep.boxes) == 5


def test_episodes_by_name() -> None:
    assert [e.name for e in episodes("br1", 2)] == ["thpack1-1", "thpack1-2"]
    assert [e.boxes for e in episodes("br1", 2)] == [e.boxes for e in episodes("thpack1", 2)]
    assert len(list(episodes("cut", 1))) == 1
    assert len(list(episodes("rs", 4))) == 4
    with pytest.raises(ValueError, match="unknown dataset 'nope'"):
        episodes("nope", 1)
    with pytest.raises(ValueError, match="unknown dataset 'br8'"):
        episodes("br8", 1)
    assert [e.name for e in episodes("imm", 2)] == ["thpack9-1", "thpack9-2"]


def test_rs_upright_keeps_every_box_on_its_height() -> None:
    upright = list(episodes("rs-upright", 3))
    free = list(episodes("rs", 3))
    for a, b in zip(upright, free, strict=True):
        assert [(x.length, x.width, x.height) for x in a.boxes] == [(x.length, x.width, x.height) for x in b.boxes]
        assert all(x.vertical == frozenset({"height"}) for x in a.boxes)
        assert all(len(x.orientations) <= 2 for x in a.boxes)


def test_parcels_are_seeded_in_range_with_an_upright_share() -> None:
    eps = list(episodes("parcels", 4, seed=7))
    assert [e.boxes for e in eps] == [e.boxes for e in episodes("parcels", 4, seed=7)]
    assert eps[0].boxes != next(iter(episodes("parcels", 1, seed=8))).boxes
    boxes = [b for e in eps for b in e.boxes]
    assert len(boxes) == 4 * 250
    assert all(15 <= b.length <= 60 and 10 <= b.width <= 45 and 5 <= b.height <= 40 for b in boxes)
    upright = sum(b.vertical == frozenset({"height"}) for b in boxes) / len(boxes)
    assert 0.25 < upright < 0.35
    assert all(e.max_containers == 16 and (e.container.length, e.container.width) == (120, 80) for e in eps)


def test_br_like_is_shaped_like_the_br_files() -> None:
    eps = list(episodes("br-like", 6, seed=2000))
    for e in eps:
        assert (e.container.length, e.container.width, e.container.height) == (587, 233, 220)
        kinds = {(b.length, b.width, b.height, b.vertical) for b in e.boxes}
        assert len(kinds) in (3, 5, 8, 10, 12, 15, 20)
        assert all(30 <= b.length <= 120 and 25 <= b.width <= 100 and 20 <= b.height <= 80 for b in e.boxes)
        # sides sorted, and a box may stand on its largest face, also on its side, or any way up
        assert all(b.length >= b.width >= b.height for b in e.boxes)
        ways = ({"height"}, {"width", "height"}, {"length", "width", "height"})
        assert all(set(b.vertical) in ways for b in e.boxes)
        assert 0.85 < e.box_volume / e.container.volume < 1.15
        counts = Counter(e.boxes).values()
        assert max(counts) <= 2.5 * min(counts)  # about as many boxes of each type


def test_imm_like_is_shaped_like_thpack9() -> None:
    eps = list(episodes("imm-like", 8, seed=2000))
    assert [e.boxes for e in eps] == [e.boxes for e in episodes("imm-like", 8, seed=2000)]
    for e in eps:
        sides = (e.container.length, e.container.width, e.container.height)
        assert all(10 <= s <= 70 for s in sides) and e.max_containers == 64
        counts = Counter(e.boxes)
        assert 2 <= len(counts) <= 5 and all(20 <= n <= 60 for n in counts.values())
        for b in counts:  # every kind fits the container, a fifth to seven tenths of a side each way
            assert all(x <= y for x, y in zip(sorted(b.sides), sorted(sides), strict=True))
            assert all(0.2 * min(sides) - 1 <= s <= 0.7 * max(sides) + 1 for s in b.sides)


def test_imm_tiling_boxes_divide_the_container() -> None:
    eps = list(episodes("imm-tiling", 8, seed=2000))
    assert [e.boxes for e in eps] == [e.boxes for e in episodes("imm-tiling", 8, seed=2000)]
    for e in eps:
        sides = (e.container.length, e.container.width, e.container.height)
        assert e.max_containers == 64
        counts = Counter(e.boxes)
        assert 2 <= len(counts) <= 5 and all(20 <= n <= 60 for n in counts.values())
        for b in counts:
            assert 2 * b.volume <= e.container.volume or min(b.sides) == 1
            # each side but a halved one is a container side over 1..5, matched to some turn of the container
            matches = [t for t in itertools.permutations(sides)
                       if sum(any(s == c // k for k in range(1, 6)) for s, c in zip(b.sides, t, strict=True)) >= 2]
            assert matches, (b, sides)


# -- weighted parcels ------------------------------------------------------------------------------


def test_weighted_parcels_are_the_parcels_with_weights() -> None:
    plain = list(episodes("parcels", 2, seed=5))
    weighted = list(episodes("parcels-weighted", 2, seed=5))
    assert [_sides(e) for e in weighted] == [_sides(e) for e in plain]
    assert [e.boxes[0].vertical for e in weighted] == [e.boxes[0].vertical for e in plain]
    boxes = [b for e in weighted for b in e.boxes]
    assert all(b.weight > 0 for b in boxes)
    fragile = sum(b.max_load == 0 for b in boxes) / len(boxes)
    assert 0.10 < fragile < 0.20
    assert all(e.container.max_weight == 150.0 for e in weighted)
    assert [_sides(e) for e in episodes("parcels-weighted", 2, seed=5)] == [_sides(e) for e in weighted]


@pytest.mark.parametrize(
    ("name", "payload", "limited", "fragile"),
    [("parcels-payload", True, False, False), ("parcels-bearing", False, True, False),
     ("parcels-fragile", False, True, True)],
)
def test_weighted_parcel_variants(name: str, payload: bool, limited: bool, fragile: bool) -> None:
    (ep,) = episodes(name, 1)
    assert (ep.container.max_weight is not None) == payload
    assert any(b.max_load is not None for b in ep.boxes) == limited
    assert any(b.max_load == 0 for b in ep.boxes) == fragile
    assert ep.name.startswith(name)
