"""Guillotine fills (service.planning.guillotine): layouts stand fully supported under the independent
checker, reach what hand counting says a container holds, and a layout realised with too few copies
leaves out what is missing and what would hang, never a box twice."""

from __future__ import annotations

import time

import pytest

from service.engine import Box, ContainerSpec, Placement, ShipmentState, warm_up
from service.planning import guillotine
from tests.planning.test_blocks import legal


@pytest.fixture(scope="module", autouse=True)
def _warm() -> None:
    warm_up()


def test_the_raster_is_every_sum_of_the_sides() -> None:
    assert guillotine._raster(guillotine._floor(20, {6, 8})) == [6, 8, 12, 14, 16, 18, 20]
    assert guillotine._raster(guillotine._floor(5, {7})) == []
    assert guillotine._floor(20, {6, 8})[11] == 8  # a side of 11 holds what one of 8 holds


def test_a_layout_fills_what_hand_counting_says_and_stands_fully_supported() -> None:
    # thpack9 #1's shapes: an 8 x 4 x 10 box goes only twice into a 10 x 6 x 16 container (4 along its 6,
    # 10 along its 10, 8 twice along its 16); with the 2 x 6 x 8 boxes the container is full
    spec = ContainerSpec(10, 6, 16)
    big, thin = Box(8, 4, 10), Box(2, 6, 8)
    alone = guillotine.layout(10, 6, 16, guillotine.orientations([big], spec))
    assert alone is not None and len(alone) == 2
    both = guillotine.layout(10, 6, 16, guillotine.orientations([big, thin], spec))
    assert both is not None and sum(b[4] * b[5] * b[6] for b in both) == spec.volume
    kinds = [big, thin]
    steps = [(n, Placement(0, x, y, z, dx, dy, dz)) for n, (_, x, y, z, dx, dy, dz, _) in enumerate(both)]
    legal(spec, "full", [kinds[b[0]] for b in both], steps, 1)


def test_a_layout_by_value_packs_the_kinds_worth_most() -> None:
    # the same shapes priced: a thin box worth a big one packs ten thin ones (2 x 6 x 8 in 10 x 6 x 16:
    # five along x, two up), where by volume the two big ones go in first
    spec = ContainerSpec(10, 6, 16)
    big, thin = Box(8, 4, 10), Box(2, 6, 8)
    orientations = guillotine.orientations([big, thin], spec)
    priced = guillotine.layout(10, 6, 16, orientations, values=[1.0, 1.0])
    assert priced is not None and len(priced) == 10 and {b[0] for b in priced} == {1}
    only_big = guillotine.layout(10, 6, 16, orientations, values=[1.0, 0.0])
    assert only_big is not None and [b[0] for b in only_big] == [0, 0]


def test_fills_with_too_few_copies_leave_out_what_is_missing_and_what_would_hang() -> None:
    # a 4 x 4 x 4 container of 2 x 2 x 2 cubes wants 8; with 5 the layout's first layer (4) and one on top
    spec = ContainerSpec(4, 4, 4)
    cube = Box(2, 2, 2)
    empty = ShipmentState(spec, 1, "corners")
    offered = [cube] * 5
    found = guillotine.fills(empty, offered)
    assert found
    for steps in found:
        indices = [i for i, _ in steps]
        assert len(indices) == len(set(indices)) == 5
        legal(spec, "corners", offered, steps, 1)
    assert empty.n_open == 0  # the state filled from is unchanged


def test_a_layout_past_its_deadline_or_size_gives_none() -> None:
    spec = ContainerSpec(60, 52, 64)
    kinds = [Box(36, 28, 24), Box(40, 32, 20)]
    assert guillotine.layout(60, 52, 64, guillotine.orientations(kinds, spec), deadline=time.perf_counter() - 1) is None
    saved = guillotine.MAX_STATES
    try:
        guillotine.MAX_STATES = 3
        assert guillotine.layout(60, 52, 64, guillotine.orientations(kinds, spec)) is None
    finally:
        guillotine.MAX_STATES = saved
    assert guillotine.layout(60, 52, 64, guillotine.orientations(kinds, spec)) is not None
