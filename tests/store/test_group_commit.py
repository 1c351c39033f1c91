"""GroupCommit on its own (a plain commit function records batches), then inside SqliteStore."""

from __future__ import annotations

import threading
import time
from collections.abc import Sequence
from pathlib import Path

import pytest

from service.store import BoxIdConflict, StoreError, open_store
from service.store.group_commit import GroupCommit, Outcome
from tests.store.factories import placement_row, run_writers, shipment_row


class Recorder:
    """A commit function that takes `delay_s` per batch, fails items named 'bad', and records batches."""

    def __init__(self, delay_s: float = 0.0, explode: bool = False):
        self.delay_s = delay_s
        self.explode = explode
        self.batches: list[list[str]] = []
        self.lock = threading.Lock()

    def __call__(self, items: Sequence[str]) -> list[Outcome]:
        time.sleep(self.delay_s)
        if self.explode:
            raise OSError("disk on fire")
        with self.lock:
            self.batches.append(list(items))
        return [ValueError(item) if item.startswith("bad") else None for item in items]


def run_threads(group: GroupCommit[str], items: list[str]) -> dict[str, BaseException | None]:
    results: dict[str, BaseException | None] = {}
    start = threading.Barrier(len(items))

    def call(item: str) -> None:
        start.wait()
        try:
            group.submit(item)
            results[item] = None
        except BaseException as exc:
            results[item] = exc

    threads = [threading.Thread(target=call, args=(item,)) for item in items]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=30)
    return results


def test_lone_caller_commits_alone() -> None:
    recorder = Recorder()
    group = GroupCommit(recorder)
    group.submit("a")
    group.submit("b")
    assert recorder.batches == [["a"], ["b"]]
    assert group.queued == 0


def test_concurrent_callers_share_batches_and_each_gets_its_own_outcome() -> None:
    recorder = Recorder(delay_s=0.05)  # slow commits: callers pile up behind the first leader
    group = GroupCommit(recorder)
    items = [f"ok-{i}" for i in range(10)] + ["bad-1", "bad-2"]
    results = run_threads(group, items)
    committed = [item for batch in recorder.batches for item in batch]
    assert sorted(committed) == sorted(items)  # every item reached exactly one transaction
    assert max(len(batch) for batch in recorder.batches) > 1
    assert len(recorder.batches) < len(items)
    for item, outcome in results.items():
        if item.startswith("bad"):
            assert isinstance(outcome, ValueError) and str(outcome) == item
        else:
            assert outcome is None
    assert group.queued == 0


def test_batches_respect_max_batch() -> None:
    recorder = Recorder(delay_s=0.05)
    group = GroupCommit(recorder, max_batch=3)
    run_threads(group, [f"ok-{i}" for i in range(9)])
    assert max(len(batch) for batch in recorder.batches) <= 3
    assert sum(len(batch) for batch in recorder.batches) == 9


def test_a_failing_transaction_fails_every_caller_in_it() -> None:
    group = GroupCommit(Recorder(delay_s=0.02, explode=True))
    results = run_threads(group, [f"ok-{i}" for i in range(6)])
    assert all(outcome is not None for outcome in results.values())
    leaders = [o for o in results.values() if isinstance(o, OSError)]
    followers = [o for o in results.values() if isinstance(o, StoreError)]
    assert len(leaders) + len(followers) == 6 and leaders
    assert all(isinstance(f.__cause__, OSError) for f in followers)
    with pytest.raises(OSError):
        group.submit("again")  # nothing stuck in the queue


def test_sqlite_appends_to_many_shipments_at_once(tmp_path: Path) -> None:
    store = open_store(f"sqlite:///{tmp_path / 'store.db'}")
    threads, per_thread = 8, 15
    ships = [shipment_row() for _ in range(threads)]
    for ship in ships:
        store.create_shipment(ship)

    def writer(t: int) -> None:
        for seq in range(1, per_thread + 1):
            store.append_placement(placement_row(ships[t].id, seq))
            if seq == 5:  # a refused append rides in some batch: its neighbours must still commit
                with pytest.raises(BoxIdConflict):
                    store.append_placement(placement_row(ships[t].id, 6, "SKU-5"))

    errors = run_writers(writer, threads)
    try:
        assert not errors, errors
        for ship in ships:
            log = store.placements(ship.id)
            assert [(r.seq, r.box_id) for r in log] == [(s, f"SKU-{s}") for s in range(1, per_thread + 1)]
    finally:
        store.close()


def test_the_wal_is_checkpointed_in_the_background(tmp_path: Path) -> None:
    # request connections checkpoint automatically only past 10,000 WAL pages; these appends stay far
    # below that, so the main file grows only if the background checkpointer copies the WAL back
    from service.store.sqlite import CHECKPOINT_INTERVAL_S, WAL_AUTOCHECKPOINT_PAGES

    path = tmp_path / "store.db"
    store = open_store(f"sqlite:///{path}")
    try:
        ship = shipment_row()
        store.create_shipment(ship)
        empty = path.stat().st_size
        for seq in range(1, 401):
            store.append_placement(placement_row(ship.id, seq))
        wal_pages = (path.with_name("store.db-wal").stat().st_size // 4096)
        assert wal_pages < WAL_AUTOCHECKPOINT_PAGES
        deadline = time.monotonic() + 10 * CHECKPOINT_INTERVAL_S + 5
        while path.stat().st_size <= empty:
            assert time.monotonic() < deadline, "the WAL was not checkpointed"
            time.sleep(0.05)
        assert len(store.placements(ship.id)) == 400
    finally:
        store.close()
