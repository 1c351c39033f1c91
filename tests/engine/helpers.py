"""Test helpers that read the engine's state: snapshots (to prove "nothing changed"), the search
space, a state rebuilt from a log, and the conversion of engine boxes and placements into the
checker's types."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np

from service.engine import Box, ContainerSpec, Placement, ShipmentState, Support
from tests.checker import GivenBox


def snapshot(state: ShipmentState) -> dict[str, Any]:
    """Deep copies of everything a failed call must leave unchanged."""
    return {
        "n_open": state.n_open,
        "heights": state.heights[: state.n_open].copy(),
        "next_empty": bool((state.heights[state.n_open :] == 0).all()),
        "points": state.points[: state.n_points].copy(),
        "placements": list(state.placements),
        "packed_volume": state.packed_volume.copy(),
    }


def assert_unchanged(state: ShipmentState, before: dict[str, Any]) -> None:
    after = snapshot(state)
    assert after["n_open"] == before["n_open"]
    assert np.array_equal(after["heights"], before["heights"])
    assert after["next_empty"] and before["next_empty"]
    assert np.array_equal(after["points"], before["points"])
    assert after["placements"] == before["placements"]
    assert np.array_equal(after["packed_volume"], before["packed_volume"])


def search_points(state: ShipmentState, with_next: bool = False) -> np.ndarray:
    """The WallE search space (c, x, y); with_next adds (n_open, 0, 0) for the next container."""
    pts = state.points[: state.n_points]
    if with_next and state.can_open:
        pts = np.concatenate([pts, np.array([[state.n_open, 0, 0]], dtype=np.int32)])
    return pts


def replayed(
    container: ContainerSpec, max_containers: int, support: Support | str, placements: Iterable[Placement]
) -> ShipmentState:
    """A fresh state with the placements applied in order (each one checked by place)."""
    state = ShipmentState(container, max_containers, support)
    for p in placements:
        state.place(p)
    return state


def given(box: Box) -> GivenBox:
    return GivenBox(box.length, box.width, box.height, frozenset(box.vertical), box.weight, box.max_load)


def as_row(p: Placement) -> tuple[int, int, int, int, int, int, int]:
    """(c, x, y, z, dx, dy, dz), the checker's placement row."""
    return (p.container, p.x, p.y, p.z, p.dx, p.dy, p.dz)
