"""The application layer: shipments and their placements, whatever the transport.

`Packer` (packer.py) keeps each shipment's live state as a cache of its placement log, decides with
the shipment's policy (policy_set.py) and appends the choice to the store, with the per-shipment
locks, the optimistic append / catch-up / retry loop and the idempotent replay of a placed box_id,
idempotent shipment creation (Idempotency-Key), listing, retention purge and the tenant quotas.
It refuses with the errors of errors.py, which the HTTP layer (service/api) maps to problem types.
Stands on service.engine, service.policies and service.store; imports no web framework.
"""

from __future__ import annotations

from .errors import (
    BoxIdReused,
    BoxTooLarge,
    IdempotencyKeyReused,
    InvalidRequest,
    ModelNotServable,
    NoFeasiblePosition,
    OpenShipmentsQuota,
    OrderQuota,
    PackingError,
    RateLimited,
    ShipmentBusy,
    ShipmentIsClosed,
    ShipmentNotFound,
    StoreUnavailable,
)
from .packer import (
    MAX_ATTEMPTS,
    OPTIMISTIC_ATTEMPTS,
    SEQUENCES,
    ContainerLoad,
    NoEvents,
    OrderResult,
    Packer,
    PackingEvents,
    PlaceResult,
    Quotas,
    Snapshot,
)

__all__ = [
    "MAX_ATTEMPTS",
    "OPTIMISTIC_ATTEMPTS",
    "SEQUENCES",
    "BoxIdReused",
    "BoxTooLarge",
    "ContainerLoad",
    "IdempotencyKeyReused",
    "InvalidRequest",
    "ModelNotServable",
    "NoEvents",
    "NoFeasiblePosition",
    "OpenShipmentsQuota",
    "OrderQuota",
    "OrderResult",
    "Packer",
    "PackingError",
    "PackingEvents",
    "PlaceResult",
    "Quotas",
    "RateLimited",
    "ShipmentBusy",
    "ShipmentIsClosed",
    "ShipmentNotFound",
    "Snapshot",
    "StoreUnavailable",
]
