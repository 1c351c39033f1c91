"""Row factories for the store tests: valid rows with every field set, overridable by keyword."""

from __future__ import annotations

import threading
import uuid
from collections.abc import Callable
from datetime import UTC, datetime

from service.engine import ContainerSpec, Placement
from service.store import PlacementRow, ShipmentRow


def now() -> datetime:
    return datetime.now(UTC)


def shipment_row(tenant: str = "tenant-a", **fields: object) -> ShipmentRow:
    values: dict[str, object] = {
        "id": uuid.uuid4().hex,
        "tenant": tenant,
        "reference": "PO-4711",
        "container": ContainerSpec(80, 45, 60),
        "max_containers": 3,
        "policy": "walle",
        "model": None,
        "support": "corners",
        "closed": False,
        "created_at": now(),
    }
    values.update(fields)
    return ShipmentRow(**values)  # type: ignore[arg-type]


def placement_row(shipment_id: str, seq: int, box_id: str | None = None, **fields: object) -> PlacementRow:
    values: dict[str, object] = {
        "shipment_id": shipment_id,
        "seq": seq,
        "box_id": box_id if box_id is not None else f"SKU-{seq}",
        "size": (12, 7, 5),
        "vertical": ("length", "width", "height"),
        "placement": Placement(0, seq, 0, 0, 7, 12, 5, "wlh", 0.125 * seq),
        "created_at": now(),
    }
    values.update(fields)
    return PlacementRow(**values)  # type: ignore[arg-type]


def run_writers(writer: Callable[[int], None], threads: int, timeout: float = 120.0) -> list[BaseException]:
    """Run writer(0..threads-1) in threads released together by a barrier; return what they raised
    (a thread's exception is otherwise lost)."""
    errors: list[BaseException] = []
    start = threading.Barrier(threads)

    def guarded(t: int) -> None:
        try:
            start.wait()
            writer(t)
        except BaseException as exc:
            errors.append(exc)

    workers = [threading.Thread(target=guarded, args=(t,)) for t in range(threads)]
    for w in workers:
        w.start()
    for w in workers:
        w.join(timeout=timeout)
    return errors
