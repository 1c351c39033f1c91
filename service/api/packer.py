"""The live side of the service: shipments' states rebuilt from the log, decisions, appends.

Every method here is synchronous and runs in a worker thread (the routers call it through
starlette's run_in_threadpool, i.e. anyio worker threads), never on the event loop; the numba
kernels release the GIL, so decisions for different shipments run in parallel.

The store's placement log is the truth; the heightmaps here are a cache of its replay:
- `_cache` maps shipment id -> LiveShipment (state, rows, box_id index, last seq). It is bounded by
  a byte budget of heightmaps (Settings.state_cache_mb); least recently used entries are dropped
  and rebuilt by replay on their next request.
- One lock per shipment, from a fixed set of lock stripes (hash of the id), so the lock table stays
  bounded however many shipments exist; two shipments sharing a stripe only wait for each other.
- Placements are optimistic: a cached entry decides on its state as it is and appends with
  seq = last_seq + 1. Seqs are gapless and unique per shipment in the store, so the append
  succeeding proves nobody appended since; if another worker process or replica did, the store
  answers SeqConflict (or BoxIdConflict), and the entry catches up with
  `store.placements(id, after_seq=last_seq)` and decides again, at most MAX_ATTEMPTS times (then
  503 busy, which needs pathological contention). One store transaction per placement, no reads.
- The shipment row is read from the store when the entry is not cached (then the log is replayed),
  and before any answer the cache alone could get wrong: a repeat of a placed box_id and "closed"
  (both could hide a delete by another process). A placement into a shipment another process
  closed or deleted is refused by the append itself (ShipmentClosed), then the row is re-read.
  Tenants: the cached row's tenant must be the caller's, else the store is asked (-> 404).
- Reads (GET, close) always read the shipment row and catch up the log first.
- A box_id already in the log answers from the log: same size and same vertical set -> the stored
  placement (HTTP 200, identical body); anything else -> 409. This is checked before the closed flag,
  so a client retrying an acknowledged placement after the shipment was closed still gets its answer.
- If anything unexpected happens between deciding and applying (a StoreError whose commit may or
  may not have happened), the entry is dropped: the next request rebuilds it from the log.
"""

from __future__ import annotations

import logging
import math
import threading
import uuid
import zlib
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Any

from service.engine import Box, ContainerSpec, InvalidInput, Placement, ShipmentState
from service.policies import HEURISTICS, Policy, make_policy
from service.policies.models import ModelRegistry, ModelUnavailable
from service.problems import Problem, ProblemType
from service.settings import Settings
from service.store import (
    BoxIdConflict,
    PlacementRow,
    SeqConflict,
    ShipmentClosed,
    ShipmentRow,
    Store,
    StoreError,
)

from .metrics import Metrics

log = logging.getLogger("service.packer")

MAX_ATTEMPTS = 32
"""Decide-and-append attempts per placement before answering 503 busy."""
LOCK_STRIPES = 1024


@dataclass
class LiveShipment:
    """One shipment's replayed log. Mutated only under the shipment's stripe lock."""

    row: ShipmentRow
    state: ShipmentState
    rows: list[PlacementRow] = field(default_factory=list)
    by_box: dict[str, PlacementRow] = field(default_factory=dict)
    counted: int = 0
    """Bytes this entry adds to the cache total, as last measured."""

    @property
    def last_seq(self) -> int:
        return len(self.rows)

    @property
    def nbytes(self) -> int:
        return int(self.state.heights.nbytes + self.state.points.nbytes)

    def apply(self, prow: PlacementRow) -> None:
        if prow.seq != self.last_seq + 1:
            raise RuntimeError(f"log of {prow.shipment_id} jumps from seq {self.last_seq} to {prow.seq}")
        self.state.place(prow.placement)
        self.rows.append(prow)
        self.by_box[prow.box_id] = prow


@dataclass(frozen=True)
class Snapshot:
    """A consistent view of one shipment for a response."""

    row: ShipmentRow
    containers_used: int
    boxes_placed: int
    fill: float
    placements: tuple[PlacementRow, ...]


@dataclass(frozen=True)
class PlaceResult:
    row: PlacementRow
    created: bool
    """False when the box_id was already placed (idempotent repeat)."""


class Packer:
    def __init__(self, store: Store, registry: ModelRegistry, settings: Settings, metrics: Metrics):
        self.store = store
        self.registry = registry
        self.settings = settings
        self.metrics = metrics
        self._budget = settings.state_cache_mb * 1024 * 1024
        self._cache: OrderedDict[str, LiveShipment] = OrderedDict()
        self._cache_bytes = 0
        self._cache_lock = threading.Lock()
        self._stripes = [threading.Lock() for _ in range(LOCK_STRIPES)]
        self._heuristics: dict[str, Policy] = {name: make_policy(name) for name in HEURISTICS}
        self._packman: dict[str, Policy] = {}
        self._packman_lock = threading.Lock()

    # -- policies ----------------------------------------------------------------------------------

    def resolve_model(self, policy: str, model: str | None) -> str | None:
        """The model id a new shipment pins (packman only). Raises Problem 422."""
        if policy != "packman":
            if model is not None:
                raise Problem(ProblemType.INVALID_INPUT, f"model applies only to policy 'packman', not {policy!r}")
            return None
        try:
            model_id = self.registry.resolve(model)
            self._policy("packman", model_id)  # fail now, not at the first box, if it cannot serve
        except ModelUnavailable as exc:
            raise Problem(ProblemType.MODEL_UNAVAILABLE, str(exc)) from None
        return model_id

    def _policy(self, name: str, model_id: str | None) -> Policy:
        if name != "packman":
            return self._heuristics[name]
        assert model_id is not None
        with self._packman_lock:
            policy = self._packman.get(model_id)
            if policy is None:
                try:
                    from service.policies.packman import PackMan  # lazy: optional until a model exists
                except ImportError as exc:
                    raise ModelUnavailable(f"policy 'packman' is not installed: {exc}") from None
                try:
                    policy = PackMan(self.registry, model_id)
                except InvalidInput as exc:
                    raise ModelUnavailable(str(exc)) from None
                except (ValueError, KeyError, RuntimeError) as exc:
                    # a session whose inputs do not match what PackMan feeds it
                    raise ModelUnavailable(f"model {model_id!r} cannot serve: {exc}") from None
                self._packman[model_id] = policy
            return policy

    def policy_statuses(self) -> list[tuple[str, bool, str | None]]:
        """(name, available, why not) for every policy the contract names."""
        out: list[tuple[str, bool, str | None]] = [(name, True, None) for name in HEURISTICS]
        try:
            model_id = self.registry.resolve(None)
            self._policy("packman", model_id)
            out.append(("packman", True, None))
        except ModelUnavailable as exc:
            out.append(("packman", False, str(exc)))
        return out

    # -- shipments ---------------------------------------------------------------------------------

    def create(
        self,
        tenant: str,
        container: ContainerSpec,
        max_containers: int,
        policy: str,
        model: str | None,
        support: str,
        reference: str | None,
    ) -> Snapshot:
        model_id = self.resolve_model(policy, model)
        row = ShipmentRow(
            id=uuid.uuid4().hex,
            tenant=tenant,
            reference=reference,
            container=container,
            max_containers=max_containers,
            policy=policy,
            model=model_id,
            support=support,
            closed=False,
            created_at=datetime.now(UTC),
        )
        self._store_call(self.store.create_shipment, row)
        live = LiveShipment(row, ShipmentState(container, max_containers, support))
        with self._stripe(row.id):
            self._remember(live)
            return self._snapshot(live, with_placements=False)

    def get(self, tenant: str, shipment_id: str, with_placements: bool = True) -> Snapshot:
        row = self._shipment(tenant, shipment_id)
        with self._stripe(shipment_id):
            live = self._caught_up(row)
            return self._snapshot(live, with_placements)

    def close(self, tenant: str, shipment_id: str) -> Snapshot:
        row = self._store_call(self.store.close_shipment, tenant, shipment_id)
        if row is None:
            raise _not_found(shipment_id)
        with self._stripe(shipment_id):
            live = self._caught_up(row)
            return self._snapshot(live, with_placements=False)

    def delete(self, tenant: str, shipment_id: str) -> None:
        with self._stripe(shipment_id):
            deleted = self._store_call(self.store.delete_shipment, tenant, shipment_id)
            self._forget(shipment_id)
        if not deleted:
            raise _not_found(shipment_id)

    # -- placements --------------------------------------------------------------------------------

    def place(self, tenant: str, shipment_id: str, box_id: str, box: Box) -> PlaceResult:
        size = (box.length, box.width, box.height)
        vertical = tuple(d for d in ("length", "width", "height") if d in box.vertical)
        with self._stripe(shipment_id):
            live = self._cached(shipment_id)
            verified = False  # whether this request has read the shipment row from the store
            if live is None or live.row.tenant != tenant:
                live = self._caught_up(self._shipment(tenant, shipment_id))
                verified = True
            for _ in range(MAX_ATTEMPTS):
                known = live.by_box.get(box_id)
                if (known is not None or live.row.closed) and not verified:
                    # answers from the cache alone could miss a delete by another process
                    live = self._caught_up(self._shipment(tenant, shipment_id))
                    verified = True
                    continue
                if known is not None:
                    return PlaceResult(_same_box(known, size, vertical), created=False)
                if live.row.closed:
                    raise _closed(shipment_id)
                prow = self._decide(live, box_id, box, size, vertical)
                try:
                    self.store.append_placement(prow)
                except (SeqConflict, BoxIdConflict):
                    # another process appended first (maybe this very box): catch up, decide again
                    live = self._caught_up(live.row)
                    continue
                except ShipmentClosed:
                    # closed or deleted meanwhile: 404 from _shipment, or the checks above answer
                    live = self._caught_up(self._shipment(tenant, shipment_id))
                    verified = True
                    continue
                except StoreError as exc:
                    # the commit may or may not have happened: rebuild from the log next time
                    self._forget(shipment_id)
                    raise _store_down(exc) from None
                live.apply(prow)
                self._account(live)
                self.metrics.placements.labels(policy=live.row.policy).inc()
                return PlaceResult(prow, created=True)
        raise Problem(
            ProblemType.BUSY,
            f"shipment {shipment_id} kept changing under {MAX_ATTEMPTS} attempts; retry",
            headers={"Retry-After": "1"},
        )

    def _decide(
        self, live: LiveShipment, box_id: str, box: Box, size: tuple[int, int, int], vertical: tuple[str, ...]
    ) -> PlacementRow:
        """The policy's choice as the next log row (seq = last + 1). Raises Problem 422."""
        row = live.row
        try:
            policy = self._policy(row.policy, row.model)
        except ModelUnavailable as exc:
            raise Problem(ProblemType.MODEL_UNAVAILABLE, str(exc)) from None
        try:
            choice = policy.choose(live.state, box)
        except InvalidInput as exc:  # the box fits no container in any allowed orientation
            self.metrics.rejections.labels(policy=row.policy, reason="box-too-large").inc()
            raise Problem(ProblemType.INVALID_INPUT, str(exc)) from None
        if choice is None:
            self.metrics.rejections.labels(policy=row.policy, reason="no-feasible-position").inc()
            raise Problem(
                ProblemType.NO_FEASIBLE_POSITION,
                f"box {box_id!r} ({size[0]}x{size[1]}x{size[2]}) fits in none of the "
                f"{live.state.n_open} open containers and max_containers={row.max_containers} is reached",
            )
        return PlacementRow(
            shipment_id=row.id,
            seq=live.last_seq + 1,
            box_id=box_id,
            size=size,
            vertical=vertical,
            placement=_finite_score(choice),
            created_at=datetime.now(UTC),
        )

    # -- cache -------------------------------------------------------------------------------------

    def _stripe(self, shipment_id: str) -> threading.Lock:
        return self._stripes[zlib.crc32(shipment_id.encode()) % LOCK_STRIPES]

    def _cached(self, shipment_id: str) -> LiveShipment | None:
        with self._cache_lock:
            live = self._cache.get(shipment_id)
            if live is not None:
                self._cache.move_to_end(shipment_id)
            return live

    def _shipment(self, tenant: str, shipment_id: str) -> ShipmentRow:
        row = self._store_call(self.store.get_shipment, tenant, shipment_id)
        if row is None:
            self._forget(shipment_id)
            raise _not_found(shipment_id)
        return row

    def _caught_up(self, row: ShipmentRow) -> LiveShipment:
        """The cached live shipment, brought up to the log's end (caller holds the stripe lock)."""
        with self._cache_lock:
            live = self._cache.get(row.id)
            if live is not None:
                self._cache.move_to_end(row.id)
        if live is None or live.row.created_at != row.created_at:
            live = LiveShipment(row, ShipmentState(row.container, row.max_containers, row.support))
            self._remember(live)
        live.row = row
        new_rows = self._store_call(self.store.placements, row.id, live.last_seq)
        try:
            for prow in new_rows:
                live.apply(prow)
        except (InvalidInput, RuntimeError) as exc:
            # the log is written only by this code, so this is a bug or a tampered database, not input
            self._forget(row.id)
            raise RuntimeError(f"placement log of shipment {row.id} does not replay: {exc}") from exc
        if new_rows:
            self._account(live)
        return live

    def _remember(self, live: LiveShipment) -> None:
        with self._cache_lock:
            old = self._cache.pop(live.row.id, None)
            if old is not None:
                self._cache_bytes -= old.counted
            self._cache[live.row.id] = live
            live.counted = live.nbytes
            self._cache_bytes += live.counted
            self._evict()

    def _account(self, live: LiveShipment) -> None:
        # heightmaps grow as containers open: re-measure this entry
        with self._cache_lock:
            if self._cache.get(live.row.id) is live:
                now = live.nbytes
                self._cache_bytes += now - live.counted
                live.counted = now
                self._evict()

    def _evict(self) -> None:
        # the most recently used entry always stays, even alone over the budget
        while self._cache_bytes > self._budget and len(self._cache) > 1:
            _, old = self._cache.popitem(last=False)
            self._cache_bytes -= old.counted

    def _forget(self, shipment_id: str) -> None:
        with self._cache_lock:
            old = self._cache.pop(shipment_id, None)
            if old is not None:
                self._cache_bytes -= old.counted

    def cache_info(self) -> tuple[int, int]:
        """(entries, bytes) of the live-state cache."""
        with self._cache_lock:
            return len(self._cache), self._cache_bytes

    # -- helpers -----------------------------------------------------------------------------------

    def _snapshot(self, live: LiveShipment, with_placements: bool) -> Snapshot:
        return Snapshot(
            row=live.row,
            containers_used=live.state.n_open,
            boxes_placed=live.state.boxes_placed,
            fill=live.state.fill,
            placements=tuple(live.rows) if with_placements else (),
        )

    def _store_call(self, fn: Callable[..., Any], *args: Any) -> Any:
        try:
            return fn(*args)
        except ShipmentClosed:
            raise
        except StoreError as exc:
            raise _store_down(exc) from None


def _same_box(known: PlacementRow, size: tuple[int, int, int], vertical: tuple[str, ...]) -> PlacementRow:
    if known.size == size and known.vertical == vertical:
        return known
    raise Problem(
        ProblemType.BOX_ID_CONFLICT,
        f"box_id {known.box_id!r} was placed as {known.size[0]}x{known.size[1]}x{known.size[2]} "
        f"(vertical {list(known.vertical)}), not {size[0]}x{size[1]}x{size[2]} (vertical {list(vertical)})",
    )


def _finite_score(p: Placement) -> Placement:
    # the log refuses non-finite scores; a policy should never produce one, but a NaN must not
    # turn an otherwise good placement into a 500
    if p.score is None or math.isfinite(p.score):
        return p
    return Placement(p.container, p.x, p.y, p.z, p.dx, p.dy, p.dz, p.orientation, None)


def _not_found(shipment_id: str) -> Problem:
    return Problem(ProblemType.NOT_FOUND, f"no shipment {shipment_id}")


def _closed(shipment_id: str) -> Problem:
    return Problem(ProblemType.SHIPMENT_CLOSED, f"shipment {shipment_id} is closed: it takes no more boxes")


def _store_down(exc: Exception) -> Problem:
    log.error("store failure: %s", exc)
    return Problem(ProblemType.STORE_UNAVAILABLE, "the state store is unavailable; retry", headers={"Retry-After": "1"})
