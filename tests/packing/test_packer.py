"""The application layer without HTTP: the Packer over a real store (SQLite file, PostgreSQL schema).

Each refusal is its domain error; idempotent repeats answer from the log; a second Packer on the same
database plays another worker process (its appends make this one catch up, its close and delete are
seen); a rival writer that appends before every optimistic attempt makes a placement decide under the
store's write lock (where the rival waits for it), and an order give up with ShipmentBusy.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator, Sequence
from datetime import datetime
from pathlib import Path

import pytest

from service.engine import Box, ContainerSpec
from service.packing import (
    MAX_ATTEMPTS,
    OPTIMISTIC_ATTEMPTS,
    BoxIdReused,
    BoxTooLarge,
    InvalidRequest,
    ModelNotServable,
    NoFeasiblePosition,
    Packer,
    ShipmentBusy,
    ShipmentIsClosed,
    ShipmentNotFound,
    Snapshot,
    StoreUnavailable,
)
from service.packing.live import ROW_BYTES
from service.policies import POLICY_NAMES
from service.policies.models import ModelRegistry
from service.store import IdempotencyKey, PlacementRow, ShipmentPage, ShipmentRow, Store, open_store
from tests.checker import GivenBox, replay

A, B = "tenant-a", "tenant-b"
CONTAINER = ContainerSpec(80, 45, 45)
MiB = 1024 * 1024


class Events:
    """A PackingEvents that keeps what it was told."""

    def __init__(self) -> None:
        self.placed_for: list[str] = []
        self.rejected_for: list[tuple[str, str]] = []
        self.lost_races = 0
        self.serialised_decisions = 0

    def placed(self, policy: str) -> None:
        self.placed_for.append(policy)

    def rejected(self, policy: str, reason: str) -> None:
        self.rejected_for.append((policy, reason))

    def lost_race(self) -> None:
        self.lost_races += 1

    def serialised(self) -> None:
        self.serialised_decisions += 1


@pytest.fixture
def packer_for(tmp_path: Path) -> Iterator[Callable[..., Packer]]:
    """Packer(s) over a store URL, each with its own store object (as separate processes would have)."""
    stores: list[Store] = []
    registry = ModelRegistry.load(tmp_path / "no-models")

    def make(url: str, cache_bytes: int = 64 * MiB, events: Events | None = None) -> Packer:
        store = open_store(url)
        stores.append(store)
        return Packer(store, registry, cache_bytes=cache_bytes, events=events)

    yield make
    for store in stores:
        store.close()


@pytest.fixture
def packer(packer_for: Callable[..., Packer], store_url: str) -> Packer:
    return packer_for(store_url)


def create(p: Packer, tenant: str = A, container: ContainerSpec = CONTAINER, max_containers: int = 4,
           policy: str = "walle", support: str = "corners") -> str:
    return p.create(tenant, container, max_containers, policy, None, support, None).row.id


def check_log(snap: Snapshot, boxes: dict[str, GivenBox]) -> None:
    """Seqs 1..n, and the log replays through the independent checker with the boxes as sent."""
    rows = snap.placements
    assert [r.seq for r in rows] == list(range(1, len(rows) + 1))
    c = snap.row.container
    replay(
        (c.length, c.width, c.height),
        [_placed(r) for r in rows],
        support=snap.row.support,
        max_containers=snap.row.max_containers,
        boxes=[boxes[r.box_id] for r in rows],
    )


def _placed(r: PlacementRow) -> tuple[int, int, int, int, int, int, int]:
    p = r.placement
    return (p.container, p.x, p.y, p.z, p.dx, p.dy, p.dz)


SIZES = [(25, 15, 10), (40, 20, 15), (10, 10, 10), (30, 45, 20), (15, 25, 35), (20, 20, 20)]


def sized(n: int) -> Box:
    return Box(*SIZES[n % len(SIZES)])


# -- one packer ---------------------------------------------------------------------------------------


def test_a_shipment_from_creation_to_deletion(packer: Packer) -> None:
    sid = create(packer)
    first = packer.place(A, sid, "b0", sized(0))
    assert first.created and first.row.seq == 1 and first.row.placement.container == 0
    for n in range(1, 6):
        assert packer.place(A, sid, f"b{n}", sized(n)).row.seq == n + 1
    snap = packer.get(A, sid)
    assert snap.boxes_placed == 6 and snap.containers_used >= 1 and 0 < snap.fill <= 1
    check_log(snap, {f"b{n}": GivenBox(*SIZES[n]) for n in range(6)})
    closed = packer.close(A, sid)
    assert closed.row.closed and closed.boxes_placed == 6 and closed.placements == ()
    with pytest.raises(ShipmentIsClosed, match="is closed"):
        packer.place(A, sid, "late", sized(0))
    again = packer.place(A, sid, "b0", sized(0))  # an acknowledged box still answers after the close
    assert not again.created and again.row == first.row
    packer.delete(A, sid)
    for call in (lambda: packer.get(A, sid), lambda: packer.close(A, sid), lambda: packer.delete(A, sid),
                 lambda: packer.place(A, sid, "b0", sized(0))):
        with pytest.raises(ShipmentNotFound, match=f"no shipment {sid}"):
            call()


def test_a_repeated_box_id_answers_from_the_log_or_is_refused(packer: Packer) -> None:
    sid = create(packer)
    first = packer.place(A, sid, "A", Box(10, 20, 5, frozenset({"height", "length"})))
    packer.place(A, sid, "B", Box(7, 7, 7))
    same = packer.place(A, sid, "A", Box(10, 20, 5, frozenset({"length", "height"})))
    assert not same.created and same.row == first.row
    assert first.row.vertical == ("length", "height")  # stored in canonical order
    for other in (Box(10, 20, 6, frozenset({"height", "length"})), Box(10, 20, 5)):
        with pytest.raises(BoxIdReused, match="box_id 'A' was placed as 10x20x5"):
            packer.place(A, sid, "A", other)
    assert packer.get(A, sid).boxes_placed == 2


def test_refusals_change_nothing_and_are_reported(packer_for: Callable[..., Packer], store_url: str) -> None:
    events = Events()
    packer = packer_for(store_url, events=events)
    sid = create(packer, container=ContainerSpec(10, 10, 10), max_containers=2, policy="first_fit")
    packer.place(A, sid, "a", Box(10, 10, 6))
    assert packer.place(A, sid, "b", Box(10, 10, 6)).row.placement.container == 1
    before = packer.get(A, sid)
    with pytest.raises(NoFeasiblePosition, match="fits in none of the 2 open containers"):
        packer.place(A, sid, "c", Box(10, 10, 6))
    with pytest.raises(BoxTooLarge, match="does not fit container 10x10x10") as too_large:
        packer.place(A, sid, "big", Box(11, 5, 5, frozenset({"height"})))
    assert isinstance(too_large.value, InvalidRequest)
    assert packer.get(A, sid) == before
    assert packer.place(A, sid, "c", Box(10, 10, 4)).row.seq == 3  # the refused box_id was not recorded
    assert events.placed_for == ["first_fit"] * 3
    assert events.rejected_for == [("first_fit", "no-feasible-position"), ("first_fit", "box-too-large")]


def test_model_rules_and_policy_statuses(packer: Packer) -> None:
    with pytest.raises(InvalidRequest, match="model applies only to policy 'packman'"):
        packer.create(A, CONTAINER, 4, "walle", "packman-v1", "corners", None)
    with pytest.raises(ModelNotServable, match="no PackMan model is registered"):
        packer.create(A, CONTAINER, 4, "packman", None, "corners", None)
    statuses = packer.policies.statuses()
    assert [name for name, _, _ in statuses] == list(POLICY_NAMES)
    assert all(ok for name, ok, _ in statuses if name != "packman")
    assert [(ok, why) for name, ok, why in statuses if name == "packman"] == [
        (False, "no PackMan model is registered: policy 'packman' is unavailable")
    ]


def test_another_tenant_finds_nothing_and_changes_nothing(packer: Packer) -> None:
    sid = create(packer)
    packer.place(A, sid, "x", Box(5, 5, 5))
    for call in (lambda: packer.get(B, sid), lambda: packer.place(B, sid, "y", Box(5, 5, 5)),
                 lambda: packer.close(B, sid), lambda: packer.delete(B, sid)):
        with pytest.raises(ShipmentNotFound):
            call()
    mine = packer.get(A, sid)
    assert not mine.row.closed and [r.box_id for r in mine.placements] == ["x"]


def test_evicted_states_are_rebuilt_from_the_log(packer_for: Callable[..., Packer], store_url: str) -> None:
    # 1 MiB holds about one shipment of 500 x 500 containers (1 MB of int32 heights each)
    packer = packer_for(store_url, cache_bytes=MiB)
    big = ContainerSpec(500, 500, 50)
    sids = [create(packer, container=big, max_containers=2) for _ in range(3)]
    answers: dict[str, list[PlacementRow]] = {sid: [] for sid in sids}
    for n in range(4):
        for sid in sids:
            answers[sid].append(packer.place(A, sid, f"b{n}", Box(250, 250, 20)).row)
    entries, used = packer.cache_info()
    assert entries < 3 and used <= MiB + 2 * 500 * 500 * 4
    for sid in sids:
        assert list(packer.get(A, sid).placements) == answers[sid]
        assert packer.place(A, sid, "b0", Box(250, 250, 20)).row == answers[sid][0]


def test_a_state_rebuilt_from_the_log_decides_as_the_cached_one(
    packer_for: Callable[..., Packer], store_url: str
) -> None:
    # feature_score's dead-gap terms read the sides and box kinds placed so far: a packer that rebuilds a
    # shipment from its log (nothing cached) must decide the next boxes exactly as the one that holds it
    one = packer_for(store_url)
    kinds = [Box(25, 15, 10), Box(40, 20, 15), Box(25, 15, 10), Box(20, 20, 20)]
    sids = [create(one, policy="feature_score", max_containers=8) for _ in range(2)]
    for n in range(30):
        rows = [one.place(A, sid, f"b{n}", kinds[n % len(kinds)]).row for sid in sids]
        assert rows[0].placement == rows[1].placement
    placed = [r.placement for r in one.get(A, sids[0]).placements]
    assert len({tuple(sorted((p.dx, p.dy, p.dz))) for p in placed}) == 3 < len(placed)  # repetition 0.9
    two = packer_for(store_url)  # a second process: it replays the log before its first decision
    for n in range(30, 45):
        box = kinds[(n * 7) % len(kinds)]
        cached, rebuilt = one.place(A, sids[0], f"b{n}", box).row, two.place(A, sids[1], f"b{n}", box).row
        assert cached.placement == rebuilt.placement, f"box {n}"


def test_an_unreachable_store_is_store_unavailable(packer_for: Callable[..., Packer], tmp_path: Path) -> None:
    packer = packer_for(f"sqlite:///{tmp_path / 'no-such-dir' / 'x.db'}")
    with pytest.raises(StoreUnavailable, match="retry"):
        create(packer)
    for call in (lambda: packer.get(A, "ab" * 16), lambda: packer.close(A, "ab" * 16),
                 lambda: packer.delete(A, "ab" * 16), lambda: packer.place(A, "ab" * 16, "b", Box(1, 1, 1))):
        with pytest.raises(StoreUnavailable):
            call()


# -- two packers on one database: two worker processes ------------------------------------------------


def test_a_second_process_appends_and_this_one_catches_up(
    packer_for: Callable[..., Packer], store_url: str
) -> None:
    one, two = packer_for(store_url), packer_for(store_url)
    sid = create(one)
    boxes: dict[str, GivenBox] = {}
    for n in range(3):
        one.place(A, sid, f"one-{n}", sized(n))
        boxes[f"one-{n}"] = GivenBox(*SIZES[n % 6])
    for n in range(3):  # `two` has nothing cached: it replays the log first
        assert two.place(A, sid, f"two-{n}", sized(n + 3)).row.seq == 4 + n
        boxes[f"two-{n}"] = GivenBox(*SIZES[(n + 3) % 6])
    # `one` decides on its stale cache, loses the seq race, catches up and decides again
    late = one.place(A, sid, "one-3", sized(3))
    boxes["one-3"] = GivenBox(*SIZES[3])
    assert late.created and late.row.seq == 7
    assert one.place(A, sid, "two-0", sized(3)).row == two.get(A, sid).placements[3]  # repeat from the log
    check_log(two.get(A, sid), boxes)
    assert one.get(A, sid).placements == two.get(A, sid).placements


def test_a_close_or_delete_by_another_process_is_seen(packer_for: Callable[..., Packer], store_url: str) -> None:
    one, two = packer_for(store_url), packer_for(store_url)
    sid = create(one)
    placed = one.place(A, sid, "x", Box(5, 5, 5))
    two.close(A, sid)
    with pytest.raises(ShipmentIsClosed):
        one.place(A, sid, "y", Box(5, 5, 5))  # `one` still caches it open: the append refuses it
    assert one.place(A, sid, "x", Box(5, 5, 5)).row == placed.row
    two.delete(A, sid)
    with pytest.raises(ShipmentNotFound):
        one.place(A, sid, "x", Box(5, 5, 5))  # a repeat is not answered from the cache of a deleted shipment


class Contended:
    """A real store whose every optimistic append is preceded by a rival process placing a box in the same
    shipment. Inside append_serialised's decision the rival tries once more, from a thread: it must wait
    for the lock, so its box lands after the decided one."""

    def __init__(self, inner: Store, rival: Packer):
        self.inner, self.rival, self.rival_boxes = inner, rival, 0
        self.rivals_under_lock: list[threading.Thread] = []

    def _rival_places(self, shipment_id: str) -> None:
        self.rival.place(A, shipment_id, f"rival-{self.rival_boxes}", Box(1, 1, 1))
        self.rival_boxes += 1

    def append_placement(self, row: PlacementRow) -> None:
        self._rival_places(row.shipment_id)
        self.inner.append_placement(row)

    def append_placements(self, rows: Sequence[PlacementRow]) -> None:
        self._rival_places(rows[0].shipment_id)
        self.inner.append_placements(rows)

    def append_serialised(
        self,
        shipment_id: str,
        after_seq: int,
        decide: Callable[[bool | None, list[PlacementRow]], Sequence[PlacementRow]],
    ) -> None:
        def decide_with_a_rival(closed: bool | None, entries: list[PlacementRow]) -> Sequence[PlacementRow]:
            rival = threading.Thread(target=self._rival_places, args=(shipment_id,))
            rival.start()
            rival.join(0.3)  # long enough for its append to reach the lock
            self.rivals_under_lock.append(rival)
            return decide(closed, entries)

        self.inner.append_serialised(shipment_id, after_seq, decide_with_a_rival)

    def create_shipment(
        self, row: ShipmentRow, key: IdempotencyKey | None = None, max_open: int | None = None
    ) -> ShipmentRow:
        return self.inner.create_shipment(row, key, max_open)

    def list_shipments(self, page: ShipmentPage) -> list[ShipmentRow]:
        return self.inner.list_shipments(page)

    def purge(self, closed_before: datetime, keys_before: datetime) -> tuple[int, int]:
        return self.inner.purge(closed_before, keys_before)

    def take_tokens(self, tenant: str, n: int, rate: float, burst: float) -> float:
        return self.inner.take_tokens(tenant, n, rate, burst)

    def get_shipment(self, tenant: str, shipment_id: str) -> ShipmentRow | None:
        return self.inner.get_shipment(tenant, shipment_id)

    def placements(self, shipment_id: str, after_seq: int = 0) -> list[PlacementRow]:
        return self.inner.placements(shipment_id, after_seq)

    def find_placement(self, shipment_id: str, box_id: str) -> PlacementRow | None:
        return self.inner.find_placement(shipment_id, box_id)

    def close_shipment(self, tenant: str, shipment_id: str) -> ShipmentRow | None:
        return self.inner.close_shipment(tenant, shipment_id)

    def delete_shipment(self, tenant: str, shipment_id: str) -> bool:
        return self.inner.delete_shipment(tenant, shipment_id)

    def ping(self) -> None:
        self.inner.ping()

    def close(self) -> None:
        self.inner.close()


@pytest.fixture
def contended(packer_for: Callable[..., Packer], store_url: str, tmp_path: Path) -> Iterator[tuple[Packer, Contended]]:
    store = Contended(open_store(store_url), packer_for(store_url))
    try:
        packer = Packer(store, ModelRegistry.load(tmp_path / "no-models"), cache_bytes=64 * MiB, events=Events())
        yield packer, store
    finally:
        store.close()


def test_a_placement_that_keeps_losing_races_decides_under_the_lock(contended: tuple[Packer, Contended]) -> None:
    packer, store = contended
    sid = create(packer)
    placed = packer.place(A, sid, "mine", Box(2, 2, 2))
    # it lost OPTIMISTIC_ATTEMPTS races, then decided with the rival's next append waiting on the lock
    assert placed.row.seq == OPTIMISTIC_ATTEMPTS + 1
    store.rivals_under_lock[0].join(10)
    snap = store.rival.get(A, sid)
    assert [r.box_id for r in snap.placements] == [*(f"rival-{n}" for n in range(OPTIMISTIC_ATTEMPTS)), "mine",
                                                     f"rival-{OPTIMISTIC_ATTEMPTS}"]
    assert packer.place(A, sid, "mine", Box(2, 2, 2)).created is False  # a retry answers from the log
    events = packer.events
    assert isinstance(events, Events)
    assert (events.lost_races, events.serialised_decisions, events.placed_for) == (OPTIMISTIC_ATTEMPTS, 1, ["walle"])


def test_a_pick_that_keeps_losing_races_decides_under_the_lock(contended: tuple[Packer, Contended]) -> None:
    packer, store = contended
    sid = create(packer)
    picked = packer.pick(A, sid, [("p", Box(2, 2, 2)), ("q", Box(3, 3, 3))])
    assert picked.row.seq == OPTIMISTIC_ATTEMPTS + 1
    store.rivals_under_lock[0].join(10)
    assert store.rival.get(A, sid).boxes_placed == OPTIMISTIC_ATTEMPTS + 2


@pytest.mark.parametrize("change", ["close", "delete"])
def test_a_closed_or_deleted_shipment_is_answered_from_under_the_lock(
    contended: tuple[Packer, Contended], packer_for: Callable[..., Packer], store_url: str, change: str
) -> None:
    packer, store = contended
    sid = create(packer)
    other = packer_for(store_url)
    packer.place(A, sid, "early", Box(2, 2, 2))  # cached here, placed after three lost races
    locked: list[bool | None] = []

    def close_then_decide(
        shipment_id: str, after_seq: int, decide: Callable[[bool | None, list[PlacementRow]], Sequence[PlacementRow]]
    ) -> None:
        # after the lost races, before the locked attempt reads the shipment
        if change == "close":
            other.close(A, shipment_id)
        else:
            other.delete(A, shipment_id)

        def seen(closed: bool | None, entries: list[PlacementRow]) -> Sequence[PlacementRow]:
            locked.append(closed)
            return decide(closed, entries)

        store.inner.append_serialised(shipment_id, after_seq, seen)

    store.append_serialised = close_then_decide  # type: ignore[method-assign]
    if change == "delete":
        with pytest.raises(ShipmentNotFound):
            packer.place(A, sid, "mine", Box(2, 2, 2))
        assert locked == [None]  # the locked attempt found no shipment and decided nothing
        return
    with pytest.raises(ShipmentIsClosed):
        packer.place(A, sid, "mine", Box(2, 2, 2))
    assert locked == [True]  # the locked attempt read the shipment closed and decided nothing
    assert "mine" not in {r.box_id for r in other.get(A, sid).placements}
    # a retry of a box placed before the close still answers from the log
    assert packer.place(A, sid, "early", Box(2, 2, 2)).created is False


def test_an_order_that_keeps_losing_races_is_busy(contended: tuple[Packer, Contended]) -> None:
    packer, store = contended
    sid = create(packer)
    with pytest.raises(ShipmentBusy, match=f"kept changing under {MAX_ATTEMPTS} attempts"):
        packer.order(A, sid, [("o1", Box(2, 2, 2)), ("o2", Box(3, 3, 3))], "given")
    snap = store.rival.get(A, sid)
    assert store.rival_boxes == MAX_ATTEMPTS == snap.boxes_placed
    assert not {"o1", "o2"} & {r.box_id for r in snap.placements}
    store.append_placements = store.inner.append_placements  # type: ignore[method-assign]  # the rival stops
    assert [p.seq for p in packer.order(A, sid, [("o1", Box(2, 2, 2))], "given").rows] == [MAX_ATTEMPTS + 1]


def test_closing_drops_the_cached_state_and_rows_count_in_the_budget(
    packer_for: Callable[..., Packer], store_url: str
) -> None:
    packer = packer_for(store_url)
    sid = create(packer)
    placed = [packer.place(A, sid, f"b{n}", Box(10, 10, 10)).row for n in range(5)]
    entries, used = packer.cache_info()
    assert entries == 1
    heights = used - 5 * ROW_BYTES
    packer.place(A, sid, "b5", Box(10, 10, 10))
    assert packer.cache_info() == (1, heights + 6 * ROW_BYTES)
    packer.close(A, sid)
    assert packer.cache_info() == (0, 0)
    assert list(packer.get(A, sid).placements)[:5] == placed  # replayed from the log
