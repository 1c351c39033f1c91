"""Column lists and row <-> tuple codecs shared by both backends.

Every field is its own column (no pickles, no JSON blobs). Both backends use the same column names
and order; only the representation of created_at (SQLite: ISO-8601 text, PostgreSQL: timestamptz)
and of closed (SQLite: 0/1, PostgreSQL: boolean) differ, and created_at is the last column of both
tables so a backend can convert it in one place.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from service.engine import ContainerSpec, Placement

from .rows import PlacementRow, ShipmentRow, decode_vertical, encode_vertical

SHIPMENT_COLUMNS = (
    "id",
    "tenant",
    "reference",
    "container_length",
    "container_width",
    "container_height",
    "max_containers",
    "policy",
    "model",
    "support",
    "closed",
    "created_at",
)

PLACEMENT_COLUMNS = (
    "shipment_id",
    "seq",
    "box_id",
    "box_length",
    "box_width",
    "box_height",
    "vertical",
    "container",
    "x",
    "y",
    "z",
    "dx",
    "dy",
    "dz",
    "orientation",
    "score",
    "created_at",
)


def shipment_values(row: ShipmentRow) -> tuple[Any, ...]:
    c = row.container
    return (
        row.id,
        row.tenant,
        row.reference,
        c.length,
        c.width,
        c.height,
        row.max_containers,
        row.policy,
        row.model,
        row.support,
        row.closed,
        row.created_at,
    )


def shipment_from(values: Sequence[Any]) -> ShipmentRow:
    (id_, tenant, reference, length, width, height, max_containers, policy, model, support, closed, created_at) = values
    return ShipmentRow(
        id=id_,
        tenant=tenant,
        reference=reference,
        container=ContainerSpec(length, width, height),
        max_containers=max_containers,
        policy=policy,
        model=model,
        support=support,
        closed=bool(closed),
        created_at=created_at,
    )


def placement_values(row: PlacementRow) -> tuple[Any, ...]:
    p = row.placement
    # int()/float() because policies may hand over numpy scalars, which the drivers do not all bind
    return (
        row.shipment_id,
        row.seq,
        row.box_id,
        *(int(side) for side in row.size),
        encode_vertical(row.vertical),
        int(p.container),
        int(p.x),
        int(p.y),
        int(p.z),
        int(p.dx),
        int(p.dy),
        int(p.dz),
        p.orientation,
        None if p.score is None else float(p.score),
        row.created_at,
    )


def placement_from(values: Sequence[Any]) -> PlacementRow:
    (shipment_id, seq, box_id, bl, bw, bh, vertical, c, x, y, z, dx, dy, dz, orientation, score, created_at) = values
    return PlacementRow(
        shipment_id=shipment_id,
        seq=seq,
        box_id=box_id,
        size=(bl, bw, bh),
        vertical=decode_vertical(vertical),
        placement=Placement(c, x, y, z, dx, dy, dz, orientation, score),
        created_at=created_at,
    )
