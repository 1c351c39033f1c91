"""The Packer: shipments' states rebuilt from the log, decisions, appends.

Every method here is synchronous and blocking; the HTTP layer calls it from worker threads, never on
its event loop. The numba kernels release the GIL, so decisions for different shipments run in
parallel.

The store's placement log is the truth; the heightmaps here are a cache of its replay:
- The cache (live.LiveCache) maps shipment id -> LiveShipment (state, rows, box_id index, last seq). It
  is bounded by a byte budget of heightmaps and replayed rows; least recently used entries are dropped
  and rebuilt by replay on their next request. Closing a shipment drops its entry at once.
- One lock per shipment, from a fixed set of lock stripes (hash of the id), so the lock table stays
  bounded however many shipments exist; two shipments sharing a stripe only wait for each other.
- Placements are optimistic: a cached entry decides on its state as it is and appends with
  seq = last_seq + 1. Seqs are gapless and unique per shipment in the store, so the append
  succeeding proves nobody appended since; if another worker process or replica did, the store
  answers SeqConflict (or BoxIdConflict), and the entry catches up with
  `store.placements(id, after_seq=last_seq)` and decides again. After OPTIMISTIC_ATTEMPTS lost races
  a placement or pick decides once more inside store.append_serialised, holding the store's write
  lock for that shipment from the catch-up to the commit, so it cannot lose again (an order, whose
  search must not hold the lock, retries up to MAX_ATTEMPTS, then ShipmentBusy). One store
  transaction per placement, no reads, unless a race was lost.
- The shipment row is read from the store when the entry is not cached (then the log is replayed),
  and before any answer the cache alone could get wrong: a repeat of a placed box_id and "closed"
  (both could hide a delete by another process). A placement into a shipment another process
  closed or deleted is refused by the append itself (ShipmentClosed), then the row is re-read.
  Tenants: the cached row's tenant must be the caller's, else the store is asked (-> not found).
- Reads (get, close) always read the shipment row and catch up the log first.
- A box_id already in the log answers from the log: same size and same vertical set -> the stored
  placement (created=False); anything else -> BoxIdReused. This is checked before the closed flag,
  so a client retrying an acknowledged placement after the shipment was closed still gets its answer.
- If anything unexpected happens between deciding and applying (a StoreError whose commit may or
  may not have happened), the entry is dropped: the next request rebuilds it from the log.
- Creation may carry an idempotency key (the client's key and the fingerprint of its request): the
  store keeps it with the shipment for key_ttl, and a repeat answers the first shipment (created=False)
  or IdempotencyKeyReused for another request.
- Quotas (all off by default), every one kept in the store so that it holds across worker processes
  and replicas: open shipments per tenant (counted in the creation's transaction), placements per
  second per tenant (a token bucket row; a placement or pick takes 1, an order one per box, a dry
  run none; a retry of a placed box takes its token too, the check coming before the log is read),
  boxes per order (checked on the request alone).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import threading
import uuid
import zlib
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from typing import Any, Generic, Protocol, TypeVar

from service import planning
from service.engine import Box, ContainerSpec, Grid, InvalidInput, Placement
from service.engine.units import CENTIMETRE_CELLS, Number
from service.policies import Policy
from service.policies.models import ModelRegistry
from service.store import (
    BoxIdConflict,
    IdempotencyKey,
    IdempotencyKeyConflict,
    PlacementRow,
    QuotaReached,
    SeqConflict,
    ShipmentClosed,
    ShipmentPage,
    ShipmentRow,
    Store,
    StoreError,
)

from .errors import (
    BoxIdReused,
    BoxTooLarge,
    IdempotencyKeyReused,
    InvalidRequest,
    NoFeasiblePosition,
    OpenShipmentsQuota,
    OrderQuota,
    RateLimited,
    ShipmentBusy,
    ShipmentIsClosed,
    ShipmentNotFound,
    StoreUnavailable,
)
from .live import LiveCache, LiveShipment
from .policy_set import PolicySet

log = logging.getLogger("service.packer")

OPTIMISTIC_ATTEMPTS = 3
"""Lost optimistic races of a placement or pick before it decides with the store's write lock held."""
MAX_ATTEMPTS = 32
"""Lost optimistic races of an order (which never holds the lock while it searches) before ShipmentBusy."""
LOCK_STRIPES = 1024


class PackingEvents(Protocol):
    """What the Packer reports as it goes (the HTTP layer counts them as metrics)."""

    def placed(self, policy: str) -> None:
        """A placement was committed (not an idempotent repeat)."""

    def rejected(self, policy: str, reason: str) -> None:
        """A box was refused after validation; reason "no-feasible-position" or "box-too-large"."""

    def lost_race(self) -> None:
        """An optimistic append lost to another writer (the decision is made again)."""

    def serialised(self) -> None:
        """A placement or pick decided with the store's write lock held, after OPTIMISTIC_ATTEMPTS lost races."""


class NoEvents:
    def placed(self, policy: str) -> None:
        pass

    def rejected(self, policy: str, reason: str) -> None:
        pass

    def lost_race(self) -> None:
        pass

    def serialised(self) -> None:
        pass


@dataclass(frozen=True)
class Snapshot:
    """A consistent view of one shipment for a response."""

    row: ShipmentRow
    containers_used: int
    boxes_placed: int
    fill: float
    placements: tuple[PlacementRow, ...]
    created: bool = True
    """False when an idempotency key answered an earlier creation."""
    loads: tuple[ContainerLoad, ...] = ()
    """Per open container, its weight and centre of gravity (empty when no box has a weight)."""
    kinds: tuple[int, ...] = ()
    """Per open container, its type (position in row.types); empty with one type."""
    cost: float | None = None
    """What the open containers cost by their types; None with one type."""

    def spec_of(self, c: int) -> ContainerSpec:
        """Container c's type (the shipment's container with one type)."""
        return self.row.types[self.kinds[c]] if self.kinds else self.row.container


@dataclass(frozen=True)
class ContainerLoad:
    """What one container holds by weight."""

    weight: float
    """kg of boxes in it."""
    centre_of_gravity: tuple[float, float, float] | None
    """(x, y, z) in cells from the container's origin corner; None when it holds no weight."""


@dataclass(frozen=True)
class Quotas:
    """Per-tenant limits (None: no limit), the same for every tenant."""

    open_shipments: int | None = None
    placements_per_s: float | None = None
    burst: float | None = None
    """Bucket size of placements_per_s; None: max(1, placements_per_s)."""
    boxes_per_order: int | None = None


T = TypeVar("T")


@dataclass(frozen=True)
class _Planned(Generic[T]):
    """What one attempt decided: the rows to append in one transaction and the answer once they are in."""

    rows: list[PlacementRow]
    result: Callable[[], T]
    store: bool = True
    """False: a dry run, answered without storing anything."""


@dataclass(frozen=True)
class PlaceResult:
    row: PlacementRow
    created: bool
    """False when the box_id was already placed (idempotent repeat)."""
    type_names: tuple[str, ...] = ()
    """The shipment's container type names by position (empty with one type), for the answer."""


@dataclass(frozen=True)
class OrderResult:
    rows: tuple[PlacementRow, ...]
    """The order's placements in loading order (seq order)."""
    unplaced: tuple[str, ...]
    """box_ids that fit nowhere, in the order's listed order."""
    containers_used: int
    """Containers open in the shipment once the order is loaded."""
    fill: float
    """Packed volume / (containers_used x container volume) once the order is loaded."""
    created: bool
    """False for a retry of a committed order (the stored result) and for a dry run."""
    cost: float | None = None
    """What the shipment's containers cost once the order is loaded (container types); None with one type."""
    type_names: tuple[str, ...] = ()


SEQUENCES = ("given", "free")
"""How an order's boxes are sequenced: as listed (planning.plan_given) or by the planner (plan_free)."""


class Packer:
    def __init__(
        self,
        store: Store,
        registry: ModelRegistry,
        cache_bytes: int,
        events: PackingEvents | None = None,
        quotas: Quotas | None = None,
        key_ttl: timedelta = timedelta(hours=24),
    ):
        self.store = store
        self.quotas = quotas or Quotas()
        self.key_ttl = key_ttl
        self.registry = registry
        self.policies = PolicySet(registry)
        self.events: PackingEvents = events or NoEvents()
        self._cache = LiveCache(cache_bytes)
        self._stripes = [threading.Lock() for _ in range(LOCK_STRIPES)]

    def cache_info(self) -> tuple[int, int]:
        """(entries, bytes) of the live-state cache."""
        return self._cache.info()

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
        idempotency: tuple[str, str] | None = None,
        grid: Grid = CENTIMETRE_CELLS,
        container_size: tuple[Number, Number, Number] | None = None,
        types: Sequence[ContainerSpec] = (),
        sequence: Sequence[int] = (),
    ) -> Snapshot:
        """A new shipment. idempotency: (the client's key, the fingerprint of its request); a key seen
        within key_ttl answers the shipment it created (created=False), or IdempotencyKeyReused.
        grid: what a cell is; container_size: the container as given in grid.unit (None: its cells)."""
        model_id = self.policies.resolve_model(policy, model)
        now = datetime.now(UTC)
        key = None if idempotency is None else IdempotencyKey(*idempotency, not_before=now - self.key_ttl)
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
            created_at=now,
            grid=grid,
            container_size=container_size,
            types=tuple(types),
            sequence=tuple(sequence),
        )
        try:
            stored: ShipmentRow = self._store_call(self.store.create_shipment, row, key, self.quotas.open_shipments)
        except IdempotencyKeyConflict:
            raise IdempotencyKeyReused(
                "this Idempotency-Key is already used for a different payload (another request body)"
            ) from None
        except QuotaReached:
            raise OpenShipmentsQuota(
                f"this tenant has {self.quotas.open_shipments} open shipments, its quota: close one first"
            ) from None
        if stored.id != row.id:  # the key's earlier shipment, as it is now
            return dataclasses.replace(self.get(tenant, stored.id, with_placements=False), created=False)
        live = LiveShipment.empty(row)
        with self._stripe(row.id):
            self._cache.remember(live)
            return _snapshot(live, with_placements=False)

    def grid(self, tenant: str, shipment_id: str) -> Grid:
        """The shipment's grid (unit and resolution: how its sizes become cells); from the cache when
        the shipment is there (it never changes), else read, which also caches the shipment."""
        with self._stripe(shipment_id):
            live = self._cache.get(shipment_id)
            if live is not None and live.row.tenant == tenant:
                return live.row.grid
            return self._caught_up(self._shipment(tenant, shipment_id)).row.grid

    def get(self, tenant: str, shipment_id: str, with_placements: bool = True) -> Snapshot:
        row = self._shipment(tenant, shipment_id)
        with self._stripe(shipment_id):
            live = self._caught_up(row)
            return _snapshot(live, with_placements)

    def close(self, tenant: str, shipment_id: str) -> Snapshot:
        row = self._store_call(self.store.close_shipment, tenant, shipment_id)
        if row is None:
            raise _not_found(shipment_id)
        with self._stripe(shipment_id):
            live = self._caught_up(row)
            snap = _snapshot(live, with_placements=False)
            # a closed shipment takes no more boxes: its memory goes back now, not when the LRU gets to it
            # (a later read or retry replays the log)
            self._cache.forget(shipment_id)
            return snap

    def list_shipments(self, page: ShipmentPage) -> list[ShipmentRow]:
        """The tenant's shipments, newest first (see Store.list_shipments)."""
        rows: list[ShipmentRow] = self._store_call(self.store.list_shipments, page)
        return rows

    def purge(self, retention: timedelta) -> tuple[int, int]:
        """Delete closed shipments older than `retention` (and idle that long) and expired idempotency
        keys; (shipments, keys) deleted. An open shipment is never deleted."""
        now = datetime.now(UTC)
        purged: tuple[int, int] = self._store_call(self.store.purge, now - retention, now - self.key_ttl)
        return purged

    def delete(self, tenant: str, shipment_id: str) -> None:
        with self._stripe(shipment_id):
            deleted = self._store_call(self.store.delete_shipment, tenant, shipment_id)
            self._cache.forget(shipment_id)
        if not deleted:
            raise _not_found(shipment_id)

    # -- placements --------------------------------------------------------------------------------

    def place(
        self, tenant: str, shipment_id: str, box_id: str, box: Box, upcoming: Sequence[Box] = ()
    ) -> PlaceResult:
        """Place one box; `upcoming` (not placed) lets the decision look ahead (planning.lookahead).

        A box_id already placed answers the stored placement, whatever `upcoming` says.
        """
        self._throttle(tenant, 1)

        def decide(live: LiveShipment) -> tuple[str, Box, Placement]:
            policy = self._policy(live)
            try:
                choice = planning.lookahead(policy, live.state, box, self._upcoming(live, upcoming))
            except InvalidInput as exc:  # the box fits no container in any allowed orientation
                self.events.rejected(live.row.policy, "box-too-large")
                raise BoxTooLarge(str(exc)) from None
            if choice is None:
                length, width, height = box.sides
                raise self._no_fit(live, f"box {box_id!r} ({length}x{width}x{height}) fits")
            return box_id, box, choice

        return self._commit(tenant, shipment_id, [(box_id, box)], decide)

    def pick(
        self, tenant: str, shipment_id: str, boxes: Sequence[tuple[str, Box]], upcoming: Sequence[Box] = ()
    ) -> PlaceResult:
        """Place the one of the buffered `boxes` (box_id, box) that planning.pick chooses.

        If one of them is already placed (same box), the request is a retry: its placement, nothing
        new placed (several placed: the latest). The box_ids must be distinct (the API checks).
        """
        self._throttle(tenant, 1)

        def decide(live: LiveShipment) -> tuple[str, Box, Placement]:
            self._check_fit(live, ((f"buffered box {bid!r}", b) for bid, b in boxes))
            chosen = planning.pick(
                self._policy(live), live.state, [b for _, b in boxes], self._upcoming(live, upcoming)
            )
            if chosen is None:
                raise self._no_fit(live, f"none of the {len(boxes)} buffered boxes fits")
            bid, b = boxes[chosen.index]
            return bid, b, chosen.placement

        return self._commit(tenant, shipment_id, boxes, decide)

    def order(
        self, tenant: str, shipment_id: str, boxes: Sequence[tuple[str, Box]], sequence: str, dry_run: bool = False
    ) -> OrderResult:
        """Plan a whole order (distinct box_ids) and commit its placements in ONE store transaction.

        A retry of a committed order answers the stored result, created=False: its placed box_ids are
        one run of the log holding only boxes of this order, each with the same box, all rows with the
        one created_at an order stamps, and more than one row unless the order is one box (so an order
        that placed a single box of several is answered 409 on retry: the price of telling it from a
        box_id another request placed). A box_id placed otherwise (by another request) -> BoxIdReused.
        dry_run: the plan, nothing stored. Nothing of
        the order fits -> NoFeasiblePosition; a box too large for the container -> BoxTooLarge.
        """
        if sequence not in SEQUENCES:
            raise InvalidRequest(f"sequence must be one of {', '.join(SEQUENCES)}, not {sequence!r}")
        most = self.quotas.boxes_per_order
        if most is not None and len(boxes) > most:
            raise OrderQuota(f"the order holds {len(boxes)} boxes; this tenant's quota is {most} boxes per order")
        if not dry_run:
            self._throttle(tenant, len(boxes))

        def plan(live: LiveShipment) -> _Planned[OrderResult]:
            rows, unplaced = self._plan_order(live, boxes, sequence)
            if dry_run:
                result = _order_result(live, list(live.rows) + rows, rows, unplaced, created=False)
                return _Planned(rows, lambda: result, store=False)
            return _Planned(rows, lambda: _order_result(live, live.rows, rows, unplaced, created=True))

        return self._optimistic(
            tenant, shipment_id, boxes, lambda live, known: self._order_retry(live, boxes, known), plan,
            self.store.append_placements, serialise=False,
        )

    def _plan_order(
        self, live: LiveShipment, boxes: Sequence[tuple[str, Box]], sequence: str
    ) -> tuple[list[PlacementRow], tuple[str, ...]]:
        self._check_fit(live, ((f"box {bid!r}", b) for bid, b in boxes))
        policy = self._policy(live)
        engine_boxes = [b for _, b in boxes]
        if sequence == "given":
            plan = planning.plan_given(policy, live.state, engine_boxes)
        else:
            plan = planning.plan_free(policy, live.state, engine_boxes)
        if not plan.steps:
            raise self._no_fit(live, f"none of the order's {len(boxes)} boxes fits")
        # one created_at for every row of the order: how a retry tells the order's run of the log apart
        stamp = datetime.now(UTC)
        kinds = plan.state.kinds
        rows = [
            dataclasses.replace(
                self._row(live, boxes[i][0], boxes[i][1], p, kinds[p.container]), seq=live.last_seq + 1 + n,
                created_at=stamp,
            )
            for n, (i, p) in enumerate(plan.steps)
        ]
        return rows, tuple(boxes[i][0] for i in plan.unplaced)

    def _order_retry(
        self, live: LiveShipment, boxes: Sequence[tuple[str, Box]], known: list[tuple[PlacementRow, Box]]
    ) -> OrderResult:
        for prow, b in known:
            _same_box(prow, b)
        ids = {bid for bid, _ in boxes}
        seqs = sorted(prow.seq for prow, _ in known)
        run = live.rows[seqs[0] - 1 : seqs[-1]]
        one_order = (
            len(run) == len(seqs)
            and all(r.box_id in ids for r in run)
            and len({r.created_at for r in run}) == 1
            # a lone row is some other request's placement unless the order is that one box
            and (len(run) > 1 or len(boxes) == 1)
        )
        if not one_order:
            placed = min(known, key=lambda k: k[0].seq)[0]
            raise BoxIdReused(
                f"box_id {placed.box_id!r} is already placement {placed.seq} of this shipment, placed by another "
                "request than this order"
            )
        unplaced = tuple(bid for bid, _ in boxes if bid not in live.by_box)
        return _order_result(live, live.rows[: seqs[-1]], run, unplaced, created=False)

    def _throttle(self, tenant: str, n: int) -> None:
        """Take n placements from the tenant's bucket, or RateLimited (nothing taken)."""
        rate = self.quotas.placements_per_s
        if rate is None:
            return
        burst = self.quotas.burst if self.quotas.burst is not None else max(1.0, rate)
        wait: float = self._store_call(self.store.take_tokens, tenant, n, rate, burst)
        if wait > 0:
            raise RateLimited(
                f"this tenant may place {rate:g} boxes per second (bursts of {burst:g}); retry in {wait:.2f} s",
                retry_after_s=max(1, math.ceil(wait)),
            )

    def _policy(self, live: LiveShipment) -> Policy:
        return self.policies.get(live.row.policy, live.row.model)

    def _upcoming(self, live: LiveShipment, upcoming: Sequence[Box]) -> Sequence[Box]:
        """The upcoming boxes, each checked to fit the container (they are information: say which not)."""
        self._check_fit(live, ((f"upcoming box #{n}", box) for n, box in enumerate(upcoming)), with_vertical=True)
        return upcoming

    def _check_fit(self, live: LiveShipment, labelled: Iterable[tuple[str, Box]], with_vertical: bool = False) -> None:
        """BoxTooLarge (counted as a rejection) for the first labelled box that fits the container in no
        allowed orientation; `with_vertical` also names the sides it may stand on."""
        payload = live.state.container.payload
        for label, box in labelled:
            if box.weight > payload:
                self.events.rejected(live.row.policy, "box-too-large")
                raise BoxTooLarge(f"{label} weighs {box.weight:g} kg, over the container's payload of {payload:g} kg")
            if not _fits_empty(live, box):
                self.events.rejected(live.row.policy, "box-too-large")
                length, width, height = box.sides
                if live.row.types:
                    raise BoxTooLarge(
                        f"{label} ({length}x{width}x{height}, {box.weight:g} kg) fits none of the container types "
                        "in any allowed orientation (by size and payload)"
                    )
                vertical = f", vertical {list(box.vertical_ordered)}" if with_vertical else ""
                raise BoxTooLarge(
                    f"{label} ({length}x{width}x{height}{vertical}) does not fit the container "
                    "in any allowed orientation"
                )

    def _no_fit(self, live: LiveShipment, what: str) -> NoFeasiblePosition:
        self.events.rejected(live.row.policy, "no-feasible-position")
        return NoFeasiblePosition(
            f"{what} in none of the {live.state.n_open} open containers and "
            f"max_containers={live.row.max_containers} is reached"
        )

    def _commit(
        self,
        tenant: str,
        shipment_id: str,
        boxes: Sequence[tuple[str, Box]],
        decide: Callable[[LiveShipment], tuple[str, Box, Placement]],
    ) -> PlaceResult:
        """The optimistic decide-and-append loop for one new placement chosen among `boxes`."""

        def repeat(live: LiveShipment, known: list[tuple[PlacementRow, Box]]) -> PlaceResult:
            for prow, b in known:
                _same_box(prow, b)
            return PlaceResult(max((prow for prow, _ in known), key=lambda r: r.seq), False, _names(live))

        def plan(live: LiveShipment) -> _Planned[PlaceResult]:
            prow = self._row(live, *decide(live))
            return _Planned([prow], lambda: PlaceResult(prow, True, _names(live)))

        def append(rows: list[PlacementRow]) -> None:
            self.store.append_placement(rows[0])  # one row: the single append (group-committed on SQLite)

        return self._optimistic(tenant, shipment_id, boxes, repeat, plan, append)

    def _optimistic(
        self,
        tenant: str,
        shipment_id: str,
        boxes: Sequence[tuple[str, Box]],
        repeat: Callable[[LiveShipment, list[tuple[PlacementRow, Box]]], T],
        plan: Callable[[LiveShipment], _Planned[T]],
        append: Callable[[list[PlacementRow]], None],
        serialise: bool = True,
    ) -> T:
        """Decide and append under the shipment's lock, optimistically: on a lost race catch up from the
        log and decide again. `repeat` answers when some of `boxes` are placed already (a retry); `plan`
        decides the new rows, which `append` stores in one transaction. After OPTIMISTIC_ATTEMPTS lost
        races, `serialise` decides once more with the store's write lock held (_serialised), which
        cannot lose: otherwise a process whose every attempt starts a round trip behind another's
        (it must first learn it lost, then catch up) can lose to it as long as that one has requests
        queued. Without `serialise` (orders, whose search may take seconds and must not hold the lock)
        it keeps trying up to MAX_ATTEMPTS, then ShipmentBusy."""
        with self._stripe(shipment_id):
            live = self._cache.get(shipment_id)
            verified = False  # whether this request has read the shipment row from the store
            if live is None or live.row.tenant != tenant:
                live = self._caught_up(self._shipment(tenant, shipment_id))
                verified = True
            lost = 0
            for _ in range(MAX_ATTEMPTS):
                if serialise and lost == OPTIMISTIC_ATTEMPTS:
                    return self._serialised(tenant, shipment_id, live, boxes, repeat, plan)
                known = [(live.by_box[bid], b) for bid, b in boxes if bid in live.by_box]
                if (known or live.row.closed) and not verified:
                    # answers from the cache alone could miss a delete by another process
                    live = self._caught_up(self._shipment(tenant, shipment_id))
                    verified = True
                    continue
                if known:
                    return repeat(live, known)
                if live.row.closed:
                    raise ShipmentIsClosed(f"shipment {shipment_id} is closed: it takes no more boxes")
                planned = plan(live)
                if not planned.store:
                    return planned.result()
                try:
                    append(planned.rows)
                except (SeqConflict, BoxIdConflict):
                    # another process appended first (maybe this very box): catch up, decide again
                    self.events.lost_race()
                    live = self._caught_up(live.row)
                    lost += 1
                    continue
                except ShipmentClosed:
                    # closed or deleted meanwhile: not found from _shipment, or the checks above answer
                    live = self._caught_up(self._shipment(tenant, shipment_id))
                    verified = True
                    continue
                except StoreError as exc:
                    self._cache.forget(shipment_id)  # the commit may or may not have happened: rebuild
                    raise _store_down(exc) from None
                return self._applied(live, planned)
        raise ShipmentBusy(f"shipment {shipment_id} kept changing under {MAX_ATTEMPTS} attempts; retry")

    def _serialised(
        self,
        tenant: str,
        shipment_id: str,
        live: LiveShipment,
        boxes: Sequence[tuple[str, Box]],
        repeat: Callable[[LiveShipment, list[tuple[PlacementRow, Box]]], T],
        plan: Callable[[LiveShipment], _Planned[T]],
    ) -> T:
        """One decide-and-append inside store.append_serialised (caller holds the stripe lock): the
        catch-up, the checks of _optimistic and the decision all see the log as the lock holds it."""
        self.events.serialised()
        answer: list[Callable[[], T]] = []
        planned_rows: list[_Planned[T]] = []

        def decide(closed: bool | None, entries: list[PlacementRow]) -> list[PlacementRow]:
            self._replay(live, entries)
            if closed is None:
                return []  # deleted: not found, below
            known = [(live.by_box[bid], b) for bid, b in boxes if bid in live.by_box]
            if known:  # before the closed flag, as in _optimistic
                answer.append(lambda: repeat(live, known))
                return []
            if closed:
                return []  # the closed answer, below
            planned = plan(live)
            if not planned.store:
                answer.append(planned.result)
                return []
            planned_rows.append(planned)
            return planned.rows

        try:
            self.store.append_serialised(shipment_id, live.last_seq, decide)
        except StoreError as exc:
            self._cache.forget(shipment_id)
            raise _store_down(exc) from None
        if planned_rows:
            return self._applied(live, planned_rows[0])
        if answer:
            return answer[0]()
        self._caught_up(self._shipment(tenant, shipment_id))  # deleted: not found
        raise ShipmentIsClosed(f"shipment {shipment_id} is closed: it takes no more boxes")

    def _applied(self, live: LiveShipment, planned: _Planned[T]) -> T:
        """Apply rows the store has committed to the cached state and answer."""
        for prow in planned.rows:
            live.apply(prow)
            self.events.placed(live.row.policy)
        self._cache.account(live)
        return planned.result()

    def _row(
        self, live: LiveShipment, box_id: str, box: Box, choice: Placement, kind: int | None = None
    ) -> PlacementRow:
        """The decision as the next log row (seq = last + 1); `kind`: its container's type (several types;
        by default the open container's, or the one a new container takes for the box)."""
        row = live.row
        state = live.state
        if state.uniform:
            kind = None
        elif kind is None:
            kind = state.kinds[choice.container] if choice.container < state.n_open else state.new_type(box)
        return PlacementRow(
            shipment_id=row.id,
            seq=live.last_seq + 1,
            box_id=box_id,
            size=box.sides,
            vertical=box.vertical_ordered,
            placement=_finite_score(choice),
            created_at=datetime.now(UTC),
            weight=box.weight,
            max_load=box.max_load,
            container_type=kind,
        )

    # -- the log and the cache ---------------------------------------------------------------------

    def _stripe(self, shipment_id: str) -> threading.Lock:
        return self._stripes[zlib.crc32(shipment_id.encode()) % LOCK_STRIPES]

    def _shipment(self, tenant: str, shipment_id: str) -> ShipmentRow:
        row = self._store_call(self.store.get_shipment, tenant, shipment_id)
        if row is None:
            self._cache.forget(shipment_id)
            raise _not_found(shipment_id)
        return row

    def _caught_up(self, row: ShipmentRow) -> LiveShipment:
        """The cached live shipment, brought up to the log's end (caller holds the stripe lock)."""
        live = self._cache.get(row.id)
        if live is None or live.row.created_at != row.created_at:
            live = LiveShipment.empty(row)
            self._cache.remember(live)
        live.row = row
        self._replay(live, self._store_call(self.store.placements, row.id, live.last_seq))
        return live

    def _replay(self, live: LiveShipment, entries: Sequence[PlacementRow]) -> None:
        """Apply log entries the cached state has not seen (caller holds the stripe lock)."""
        try:
            for prow in entries:
                live.apply(prow)
        except (InvalidInput, RuntimeError) as exc:
            # the log is written only by this code, so this is a bug or a tampered database, not input
            self._cache.forget(live.row.id)
            raise RuntimeError(f"placement log of shipment {live.row.id} does not replay: {exc}") from exc
        if entries:
            self._cache.account(live)

    def _store_call(self, fn: Callable[..., Any], *args: Any) -> Any:
        try:
            return fn(*args)
        except (ShipmentClosed, IdempotencyKeyConflict, QuotaReached):  # answers, not failures
            raise
        except StoreError as exc:
            raise _store_down(exc) from None


def _names(live: LiveShipment) -> tuple[str, ...]:
    return tuple(t.name for t in live.row.types)


def _snapshot(live: LiveShipment, with_placements: bool) -> Snapshot:
    state = live.state
    weighed = bool(state.weight[: state.n_open].any()) or state.container.max_weight is not None
    loads = tuple(
        ContainerLoad(float(state.weight[c]), state.centre_of_gravity(c)) for c in range(state.n_open)
    )
    return Snapshot(
        row=live.row,
        containers_used=state.n_open,
        boxes_placed=state.boxes_placed,
        fill=state.fill,
        placements=tuple(live.rows) if with_placements else (),
        loads=loads if weighed else (),
        kinds=() if state.uniform else tuple(state.kinds),
        cost=None if state.uniform else state.cost,
    )


def _same_box(known: PlacementRow, box: Box) -> PlacementRow:
    size, vertical = box.sides, box.vertical_ordered
    same_weights = (known.weight, known.max_load) == (box.weight, box.max_load)
    if known.size == size and known.vertical == vertical and same_weights:
        return known
    raise BoxIdReused(
        f"box_id {known.box_id!r} was placed as {known.size[0]}x{known.size[1]}x{known.size[2]} "
        f"(vertical {list(known.vertical)}{_weights(known.weight, known.max_load)}), not "
        f"{size[0]}x{size[1]}x{size[2]} (vertical {list(vertical)}{_weights(box.weight, box.max_load)})"
    )


def _weights(weight: float, max_load: float | None) -> str:
    """", 12 kg, max_load 30 kg" for a retry's refusal; empty for a box without weights (as before them)."""
    text = f", {weight:g} kg" if weight > 0 or max_load is not None else ""
    return text + (f", max_load {max_load:g} kg" if max_load is not None else "")


def _order_result(
    live: LiveShipment,
    log: Sequence[PlacementRow],
    rows: Sequence[PlacementRow],
    unplaced: tuple[str, ...],
    created: bool,
) -> OrderResult:
    """The result of an order whose rows end `log` (the shipment's log up to the order's last row)."""
    used = 1 + max(r.placement.container for r in log) if log else 0
    volume = sum(r.placement.volume for r in log)
    types = live.row.types
    if not types:
        fill = volume / (used * live.state.container.volume) if used else 0.0
        return OrderResult(tuple(rows), unplaced, used, fill, created)
    kinds: dict[int, int] = {}
    for r in log:
        if r.container_type is not None:
            kinds.setdefault(r.placement.container, r.container_type)
    capacity = sum(types[k].volume for k in kinds.values())
    cost = float(sum(types[k].cost for k in kinds.values()))
    fill = volume / capacity if capacity else 0.0
    return OrderResult(tuple(rows), unplaced, used, fill, created, cost, _names(live))


def _fits_empty(live: LiveShipment, box: Box) -> bool:
    try:
        live.state.fitting_extents(box)
    except InvalidInput:
        return False
    return True


def _finite_score(p: Placement) -> Placement:
    # the log refuses non-finite scores; a policy should never produce one, but a NaN must not
    # turn an otherwise good placement into an error
    if p.score is None or math.isfinite(p.score):
        return p
    return Placement(p.container, p.x, p.y, p.z, p.dx, p.dy, p.dz, p.orientation, None)


def _not_found(shipment_id: str) -> ShipmentNotFound:
    return ShipmentNotFound(f"no shipment {shipment_id}")


def _store_down(exc: Exception) -> StoreUnavailable:
    log.error("store failure: %s", exc)
    return StoreUnavailable("the state store is unavailable; retry")
