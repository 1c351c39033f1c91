"""The "fits no open container" cache (ShipmentState.known_unfit): a repeated misfit skips the full
search, and any placement forgets it, since a placement can level a surface for a box that did not fit."""

from __future__ import annotations

import pytest

from service.engine import Box, ContainerSpec, Placement, ShipmentState
from service.policies import HEURISTICS, WallE, make_policy
from service.policies.base import Policy

POLICIES: list[tuple[str, Policy]] = [(name, make_policy(name)) for name in HEURISTICS] + [
    ("walle:cells", WallE(search="cells"))
]
LONG = Box(3, 1, 1, frozenset({"height"}))  # only extent (3, 1, 1) fits a 3 x 1 floor


def _bumpy() -> ShipmentState:
    """One 3 x 1 x 2 container with heights [0, 1, 0]: LONG's corners are level, its middle is not."""
    state = ShipmentState(ContainerSpec(3, 1, 2), max_containers=1, support="corners")
    state.place(Placement(0, 1, 0, 0, 1, 1, 1))
    return state


@pytest.mark.parametrize(("name", "policy"), POLICIES, ids=[n for n, _ in POLICIES])
def test_misfit_is_remembered_then_forgotten_after_a_placement(name: str, policy: Policy) -> None:
    state = _bumpy()
    assert policy.choose(state, LONG) is None
    assert state.known_unfit(state.fitting_extents(LONG)[0])
    assert policy.choose(state, LONG) is None  # answered from the cache, same answer
    state.place(Placement(0, 0, 0, 0, 1, 1, 1))
    assert not state.known_unfit(state.fitting_extents(LONG)[0])
    assert policy.choose(state, LONG) is None  # heights [1, 1, 0]: still not level
    state.place(Placement(0, 2, 0, 0, 1, 1, 1))
    chosen = policy.choose(state, LONG)  # heights [1, 1, 1]: now it fits on top
    assert chosen is not None and (chosen.container, chosen.x, chosen.z, chosen.dx) == (0, 0, 1, 3)
