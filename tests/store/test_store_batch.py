"""append_placements: several rows of one shipment in one transaction, all or none, on both backends."""

from __future__ import annotations

import pytest

from service.store import BoxIdConflict, SeqConflict, ShipmentClosed, Store
from tests.store.factories import placement_row, shipment_row


def test_a_batch_commits_every_row_in_order(store: Store) -> None:
    ship = shipment_row()
    store.create_shipment(ship)
    store.append_placement(placement_row(ship.id, 1))
    batch = [placement_row(ship.id, seq) for seq in range(2, 702)]
    store.append_placements(batch)
    log = store.placements(ship.id)
    assert [r.seq for r in log] == list(range(1, 702))
    assert log[1:] == batch
    store.append_placements([])  # nothing to do
    assert len(store.placements(ship.id)) == 701


@pytest.mark.parametrize("clash", ["box_id", "seq", "closed", "absent"])
def test_a_refused_batch_writes_nothing(store: Store, clash: str) -> None:
    ship = shipment_row()
    store.create_shipment(ship)
    store.append_placement(placement_row(ship.id, 1, "first"))
    if clash == "box_id":
        # the clash is deep in the batch: the rows before it must not stay either
        batch = [placement_row(ship.id, seq) for seq in range(2, 600)] + [placement_row(ship.id, 600, "first")]
        with pytest.raises(BoxIdConflict):
            store.append_placements(batch)
    elif clash == "seq":
        with pytest.raises(SeqConflict):
            store.append_placements([placement_row(ship.id, seq) for seq in range(1, 5)])
    elif clash == "closed":
        store.close_shipment(ship.tenant, ship.id)
        with pytest.raises(ShipmentClosed):
            store.append_placements([placement_row(ship.id, seq) for seq in range(2, 5)])
    else:
        with pytest.raises(ShipmentClosed):
            store.append_placements([placement_row("0" * 32, seq) for seq in range(1, 3)])
    assert [r.box_id for r in store.placements(ship.id)] == ["first"]


def test_a_batch_that_is_not_one_run_is_a_caller_bug(store: Store) -> None:
    ship = shipment_row()
    store.create_shipment(ship)
    for rows in (
        [placement_row(ship.id, 1), placement_row(ship.id, 3)],
        [placement_row(ship.id, 1, "a"), placement_row(ship.id, 2, "a")],
        [placement_row(ship.id, 2), placement_row(ship.id, 3)],  # a gap after 0
    ):
        with pytest.raises(ValueError):
            store.append_placements(rows)
    assert store.placements(ship.id) == []
