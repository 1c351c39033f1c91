"""append_serialised: decide and append with the shipment's write lock held, on both backends."""

from __future__ import annotations

from collections.abc import Sequence

import pytest

from service.store import BoxIdConflict, PlacementRow, Store
from tests.store.factories import placement_row, shipment_row


def test_the_decision_sees_the_log_after_its_seq_and_its_rows_commit(store: Store) -> None:
    ship = shipment_row()
    store.create_shipment(ship)
    for seq in (1, 2, 3):
        store.append_placement(placement_row(ship.id, seq))
    seen: list[tuple[bool | None, list[int]]] = []

    def decide(closed: bool | None, entries: list[PlacementRow]) -> Sequence[PlacementRow]:
        seen.append((closed, [r.seq for r in entries]))
        return [placement_row(ship.id, 4), placement_row(ship.id, 5)]

    store.append_serialised(ship.id, 1, decide)
    assert seen == [(False, [2, 3])]
    assert [r.seq for r in store.placements(ship.id)] == [1, 2, 3, 4, 5]
    store.append_serialised(ship.id, 5, lambda closed, entries: [])  # deciding nothing writes nothing
    assert len(store.placements(ship.id)) == 5


def test_a_failed_decision_or_a_refused_row_writes_nothing(store: Store) -> None:
    ship = shipment_row()
    store.create_shipment(ship)
    store.append_placement(placement_row(ship.id, 1, "first"))

    def fails(closed: bool | None, entries: list[PlacementRow]) -> Sequence[PlacementRow]:
        raise RuntimeError("the policy broke")

    with pytest.raises(RuntimeError, match="the policy broke"):
        store.append_serialised(ship.id, 1, fails)
    clash = [placement_row(ship.id, 2), placement_row(ship.id, 3, "first")]
    with pytest.raises(BoxIdConflict):
        store.append_serialised(ship.id, 1, lambda c, e: clash)
    with pytest.raises(ValueError):  # a gap is a caller bug
        store.append_serialised(ship.id, 1, lambda c, e: [placement_row(ship.id, 3)])
    assert [r.box_id for r in store.placements(ship.id)] == ["first"]
    store.append_placement(placement_row(ship.id, 2))  # and the lock was given back


def test_a_closed_or_absent_shipment_is_told_to_the_decision(store: Store) -> None:
    ship = shipment_row()
    store.create_shipment(ship)
    store.close_shipment(ship.tenant, ship.id)
    told: list[bool | None] = []

    def tell(closed: bool | None, entries: list[PlacementRow]) -> Sequence[PlacementRow]:
        told.append(closed)
        return []

    store.append_serialised(ship.id, 0, tell)
    store.append_serialised("0" * 32, 0, tell)
    assert told == [True, None]
