"""The grid (service.engine.units): a box's cells hold the box, a container's cells stay inside it,
by at most one cell each way, in exact decimal arithmetic; what is refused is refused."""

from __future__ import annotations

from decimal import Decimal

import pytest
from hypothesis import given
from hypothesis import strategies as st

from service.engine import UNITS, Grid, InvalidInput

sizes = st.decimals(min_value=Decimal("0.001"), max_value=Decimal(5000), places=3)
resolutions = st.decimals(min_value=Decimal("0.01"), max_value=Decimal(50), places=2)


@given(size=sizes, resolution=resolutions)
def test_a_box_never_gets_smaller_and_gains_less_than_a_cell(size: Decimal, resolution: Decimal) -> None:
    grid = Grid.of("mm", float(resolution))
    cells = grid.box_cells("side", float(size))
    assert cells * resolution >= size > (cells - 1) * resolution
    assert cells >= 1


@given(size=sizes, resolution=resolutions)
def test_a_container_never_gets_larger_and_loses_less_than_a_cell(size: Decimal, resolution: Decimal) -> None:
    grid = Grid.of("mm", float(resolution))
    if size < resolution:
        with pytest.raises(InvalidInput, match="less than one grid cell"):
            grid.container_cells("side", float(size))
        return
    cells = grid.container_cells("side", float(size))
    assert cells * resolution <= size < (cells + 1) * resolution


@given(cells=st.integers(min_value=0, max_value=10**6), resolution=resolutions)
def test_measure_is_cells_times_resolution(cells: int, resolution: Decimal) -> None:
    measured = Grid.of("in", float(resolution)).measure(cells)
    assert measured == float(cells * resolution)  # the nearest double to the exact product
    assert isinstance(measured, int) == (cells * resolution == int(cells * resolution))


def test_defaults_are_one_centimetre_cells() -> None:
    assert Grid() == Grid.of() == Grid.of("cm")
    assert Grid().is_centimetre_cells and not Grid.of("mm").is_centimetre_cells
    assert Grid.of("mm").resolution == 10
    assert float(Grid.of("in").resolution) == pytest.approx(1 / 2.54, rel=1e-15)
    assert Grid.of("mm").box_cells("side", 25) == 3 and Grid.of("mm").container_cells("side", 25) == 2
    assert tuple(sorted(UNITS)) == UNITS


def test_floating_point_does_not_leak_into_the_cells() -> None:
    grid = Grid.of("mm", 0.1)
    assert grid.box_cells("side", 12.3) == grid.container_cells("side", 12.3) == 123
    assert grid.measure(123) == 12.3 and grid.measure(3) == 0.3
    assert Grid.of("mm", 2.5).measure(4) == 10 and isinstance(Grid.of("mm", 2.5).measure(4), int)


@pytest.mark.parametrize(
    ("make", "words"),
    [
        (lambda: Grid.of("m"), "unit must be one of"),
        (lambda: Grid.of("mm", 0), "must be > 0"),
        (lambda: Grid.of("mm", -1), "must be > 0"),
        (lambda: Grid.of("mm", float("nan")), "finite"),
        (lambda: Grid.of("mm", float("inf")), "finite"),
        (lambda: Grid.of("mm", True), "must be a number"),
        (lambda: Grid.of("mm", "5"), "must be a number"),  # type: ignore[arg-type]
        (lambda: Grid.of("mm").box_cells("box length", 0), "box length must be > 0"),
        (lambda: Grid.of("mm").box_cells("box length", float("nan")), "finite"),
        (lambda: Grid.of("mm").container_cells("container width", 5), "less than one grid cell"),
    ],
)
def test_refusals(make: object, words: str) -> None:
    with pytest.raises(InvalidInput, match=words):
        make()  # type: ignore[operator]
