"""Exceptions the store raises. The application layer (service.packing) maps them: StoreError -> store
unavailable, ConflictError family -> catch up and retry, or closed / not found.

Rows that break the store's own invariants (a naive datetime, a seq that leaves a gap, a non-finite
score) are programming errors of the caller and raise ValueError, not these.
"""

from __future__ import annotations


class StoreError(Exception):
    """The store is unreachable, closed, or failed unexpectedly. Nothing is known to have changed,
    except for a commit whose acknowledgement was lost (see append_placement)."""


class ConflictError(StoreError):
    """A write lost against a unique key or the shipment's state. Also raised by create_shipment
    for an id that already exists."""


class SeqConflict(ConflictError):
    """(shipment_id, seq) already exists: another writer appended first. Catch up and retry."""


class BoxIdConflict(ConflictError):
    """(shipment_id, box_id) already exists: the same box was placed by a concurrent request."""


class ShipmentClosed(ConflictError):
    """The shipment is closed, deleted or absent at commit time."""


class IdempotencyKeyConflict(ConflictError):
    """create_shipment: the tenant's idempotency key is already used, for a request with another
    fingerprint (and not yet expired)."""


class QuotaReached(ConflictError):
    """create_shipment: the tenant already has max_open open shipments."""
