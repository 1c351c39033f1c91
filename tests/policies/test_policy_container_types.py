"""Several container types (carton / truck selection), every policy: each new container takes the
cheapest type that holds its first box (ties: the larger volume, then the earlier listed) or the declared
sequence's, a new container opens only when no open one has a feasible position (the brute-force oracle,
one per container at its type's size, weights included), and the checker replays the log with each
container's own size and payload."""

from __future__ import annotations

from dataclasses import dataclass

import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from service.engine import DIMENSIONS, Box, ContainerSpec, InvalidInput, ShipmentState
from service.policies import HEURISTICS, make_policy
from tests.checker import GivenBox, replay
from tests.engine import brute_force as bf
from tests.engine.helpers import as_row

KILOS = st.sampled_from([0.0, 1.0, 2.5, 4.0])


@dataclass(frozen=True)
class Mixed:
    types: tuple[ContainerSpec, ...]
    sequence: tuple[int, ...]
    max_containers: int
    boxes: tuple[Box, ...]


@st.composite
def mixed(draw: st.DrawFn) -> Mixed:
    n_types = draw(st.integers(2, 3))
    types = tuple(
        ContainerSpec(
            draw(st.integers(3, 8)), draw(st.integers(3, 8)), draw(st.integers(3, 8)),
            draw(st.one_of(st.none(), st.sampled_from([6.0, 15.0]))), f"T{t}", draw(st.sampled_from([1.0, 2.0, 3.0])),
        )
        for t in range(n_types)
    )
    sequence = tuple(draw(st.lists(st.integers(0, n_types - 1), max_size=2)))
    side = st.integers(1, 5)
    vertical = st.frozensets(st.sampled_from(DIMENSIONS), min_size=1)
    limit = st.one_of(st.none(), st.none(), KILOS)
    count = draw(st.integers(1, 20))
    boxes = tuple(draw(st.builds(Box, side, side, side, vertical, KILOS, limit)) for _ in range(count))
    return Mixed(types, sequence, draw(st.integers(1, 4)), boxes)


def extents(box: Box, spec: ContainerSpec) -> list[bf.Extent]:
    return [
        e for e in bf.orientations(box.length, box.width, box.height, box.vertical)
        if e[0] <= spec.length and e[1] <= spec.width and e[2] <= spec.height
    ]


def holds(spec: ContainerSpec, box: Box) -> bool:
    return bool(extents(box, spec)) and (spec.max_weight is None or box.weight <= spec.max_weight)


def expected_type(inst: Mixed, n: int, box: Box) -> int | None:
    """The documented rule for container n's type, opened by `box`."""
    if n < len(inst.sequence):
        t = inst.sequence[n]
        return t if holds(inst.types[t], box) else None
    holding = [t for t, spec in enumerate(inst.types) if holds(spec, box)]
    return min(holding, key=lambda t: (inst.types[t].cost, -inst.types[t].volume, t)) if holding else None


@pytest.mark.parametrize("support", ["corners", "none"])
@pytest.mark.parametrize("policy_name", list(HEURISTICS))
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(inst=mixed())
def test_every_policy_follows_the_type_rules(policy_name: str, support: str, inst: Mixed) -> None:
    frame = inst.types[0]
    state = ShipmentState(frame, inst.max_containers, support, types=inst.types, sequence=inst.sequence)
    policy = make_policy(policy_name)
    oracles: list[bf.Oracle] = []
    kinds: list[int] = []
    placed: list[Box] = []
    for box in inst.boxes:
        if not any(holds(spec, box) for spec in inst.types):
            with pytest.raises(InvalidInput, match="no container type holds"):
                policy.choose(state, box)
            continue
        feasible_open = False
        for c, oracle in enumerate(oracles):
            oracle.weight = box.weight
            if oracle.candidates(extents(box, inst.types[kinds[c]]), [0]):
                feasible_open = True
        choice = policy.choose(state, box)
        if choice is None:
            assert not feasible_open
            new = expected_type(inst, len(oracles), box) if len(oracles) < inst.max_containers else None
            assert new is None, "None although a container of a type that holds the box may open"
            continue
        if choice.container == len(oracles):
            assert not feasible_open, "opened a container although an open one has a feasible position"
            t = expected_type(inst, len(oracles), box)
            assert t is not None
            spec = inst.types[t]
            oracles.append(bf.Oracle((spec.length, spec.width, spec.height), 1, support, spec.max_weight))
            kinds.append(t)
            event(f"opened a {spec.name}")
        state.place(choice, box)
        c, x, y, z, dx, dy, dz = as_row(choice)
        oracles[c].weight = 0.0
        oracles[c].apply(0, x, y, z, dx, dy, dz, box.weight, box.max_load)
        placed.append(box)
    assert state.kinds == kinds
    sizes = [(s.length, s.width, s.height, s.max_weight) for s in (inst.types[k] for k in kinds)]
    replay(
        (0, 0, 0), [as_row(p) for p in state.placements], support=support, max_containers=inst.max_containers,
        boxes=[GivenBox(*b.sides, b.vertical, b.weight, b.max_load) for b in placed], kinds=sizes,
    )
    assert state.cost == sum(inst.types[k].cost for k in kinds)


def test_a_kind_another_type_holds_does_not_break_the_capacity_ranking() -> None:
    # found by the property test above: a 4 x 1 x 1 box standing on its length fits the 5^3 type only;
    # once the flow repeats, the next 1^3 box's candidates in the 3^3 container are re-ordered by what
    # that container still takes, counting every kind seen so far, and asking it for the tall box was
    # refused (InvalidInput, an HTTP 422 for a box that fits). forecast and packman rank with it.
    types = (ContainerSpec(3, 3, 3, None, "T0", 1.0), ContainerSpec(5, 5, 5, None, "T1", 2.0))
    state = ShipmentState(types[0], 4, "none", types=types)
    policy = make_policy("feature_score")
    tall, cube = Box(4, 1, 1, vertical=("length",)), Box(1, 1, 1)
    for box, container in ((cube, 0), (tall, 1), (tall, 1), (tall, 1), (cube, 0), (cube, 0)):
        choice = policy.choose(state, box)
        assert choice is not None and choice.container == container
        state.place(choice, box)
    assert state.kinds == [0, 1]
