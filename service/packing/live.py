"""The live side of a shipment: its placement log replayed into a ShipmentState, and the bounded cache
of them (least recently used entries dropped past a byte budget: heightmaps plus ROW_BYTES per
replayed log row, so that a long-running process's memory stays bounded by the budget)."""

from __future__ import annotations

import threading
from collections import OrderedDict
from dataclasses import dataclass, field

from service.engine import Box, ShipmentState
from service.store import PlacementRow, ShipmentRow

ROW_BYTES = 512
"""What one replayed row costs in memory (the PlacementRow, its Placement, the box_id index entry):
~490 bytes measured with tracemalloc on CPython 3.11."""


@dataclass
class LiveShipment:
    """One shipment's replayed log. Mutated only under the shipment's stripe lock."""

    row: ShipmentRow
    state: ShipmentState
    rows: list[PlacementRow] = field(default_factory=list)
    by_box: dict[str, PlacementRow] = field(default_factory=dict)
    counted: int = 0
    """Bytes this entry adds to the cache total, as last measured."""
    kinds: dict[Box, Box] = field(default_factory=dict)
    """One Box per kind of box replayed: the state keeps each placement's box (ShipmentState.boxes), and a
    Box is about 350 bytes, so each row refers to its kind's instead of holding its own."""

    @classmethod
    def empty(cls, row: ShipmentRow) -> LiveShipment:
        """A shipment with nothing replayed yet."""
        return cls(row, ShipmentState(row.container, row.max_containers, row.support, row.types, row.sequence))

    @property
    def last_seq(self) -> int:
        return len(self.rows)

    @property
    def nbytes(self) -> int:
        state = self.state
        arrays = int(state.heights.nbytes + state.points.nbytes + state.bearing_nbytes)
        return arrays + ROW_BYTES * len(self.rows)

    def apply(self, prow: PlacementRow) -> None:
        if prow.seq != self.last_seq + 1:
            raise RuntimeError(f"log of {prow.shipment_id} jumps from seq {self.last_seq} to {prow.seq}")
        # the box as sent, also where it is weightless: the state keeps the kinds seen (ShipmentState.boxes)
        box = row_box(prow)
        self.state.place(prow.placement, self.kinds.setdefault(box, box), prow.container_type)
        self.rows.append(prow)
        self.by_box[prow.box_id] = prow


def row_box(prow: PlacementRow) -> Box:
    """The box of a log row, as the client sent it."""
    return Box(*prow.size, vertical=frozenset(prow.vertical), weight=prow.weight, max_load=prow.max_load)


class LiveCache:
    """shipment id -> LiveShipment, bounded by a byte budget of heightmaps. Thread-safe."""

    def __init__(self, budget_bytes: int):
        self._budget = budget_bytes
        self._entries: OrderedDict[str, LiveShipment] = OrderedDict()
        self._bytes = 0
        self._lock = threading.Lock()

    def get(self, shipment_id: str) -> LiveShipment | None:
        """The cached entry (now the most recently used), or None."""
        with self._lock:
            live = self._entries.get(shipment_id)
            if live is not None:
                self._entries.move_to_end(shipment_id)
            return live

    def remember(self, live: LiveShipment) -> None:
        with self._lock:
            old = self._entries.pop(live.row.id, None)
            if old is not None:
                self._bytes -= old.counted
            self._entries[live.row.id] = live
            live.counted = live.nbytes
            self._bytes += live.counted
            self._evict()

    def account(self, live: LiveShipment) -> None:
        """Re-measure an entry: heightmaps grow as containers open."""
        with self._lock:
            if self._entries.get(live.row.id) is live:
                now = live.nbytes
                self._bytes += now - live.counted
                live.counted = now
                self._evict()

    def forget(self, shipment_id: str) -> None:
        with self._lock:
            old = self._entries.pop(shipment_id, None)
            if old is not None:
                self._bytes -= old.counted

    def info(self) -> tuple[int, int]:
        """(entries, bytes)."""
        with self._lock:
            return len(self._entries), self._bytes

    def _evict(self) -> None:
        # the most recently used entry always stays, even alone over the budget
        while self._bytes > self._budget and len(self._entries) > 1:
            _, old = self._entries.popitem(last=False)
            self._bytes -= old.counted
