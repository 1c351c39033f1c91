"""The answers the application layer gives instead of a result. Each one is a PackingError whose
message is the detail a client reads; service/api maps each class to its problem type in one table."""

from __future__ import annotations


class PackingError(Exception):
    """A request the application layer refuses; str(error) says why, for the client."""


class ShipmentNotFound(PackingError):
    """No such shipment for this tenant (absent, deleted, or another tenant's)."""


class ShipmentIsClosed(PackingError):
    """The shipment is closed: it takes no more boxes."""


class BoxIdReused(PackingError):
    """The box_id is already placed in this shipment, with another size or vertical set."""


class NoFeasiblePosition(PackingError):
    """The box fits in no open container and no container may be opened; nothing changed."""


class InvalidRequest(PackingError):
    """Values that parse but the layer refuses (e.g. a model named for a policy other than packman)."""


class BoxTooLarge(InvalidRequest):
    """The box does not fit even an empty container in any allowed orientation."""


class ModelNotServable(PackingError):
    """The PackMan model asked for (or the default) is unknown, was refused at load, or cannot serve."""


class StoreUnavailable(PackingError):
    """The state store did not answer; retry."""


class ShipmentBusy(PackingError):
    """The shipment kept changing under every attempt (other processes appending); retry."""


class IdempotencyKeyReused(PackingError):
    """The Idempotency-Key was already used (within its lifetime) for a request with another body."""


class OpenShipmentsQuota(PackingError):
    """The tenant has as many open shipments as its quota allows: close one first."""


class OrderQuota(PackingError):
    """The order holds more boxes than the tenant's quota allows."""


class RateLimited(PackingError):
    """The tenant's placements-per-second bucket is empty; retry after retry_after_s seconds."""

    def __init__(self, message: str, retry_after_s: int):
        super().__init__(message)
        self.retry_after_s = retry_after_s
