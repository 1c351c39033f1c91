"""Several writers on one store: threads of one process, and separate processes (tests/store/appender.py).

Every test ends by reading the whole log back and checking it is exactly seq 1..n without gaps or
duplicates, holding exactly the appends that were acknowledged.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

import psycopg
import pytest

from service.store import SeqConflict, ShipmentClosed, Store, open_store
from tests.store.factories import placement_row, run_writers, shipment_row

REPO = Path(__file__).resolve().parents[2]
APPENDER = Path(__file__).with_name("appender.py")


def spawn(url: str, shipment_id: str, name: str, mode: str, count: int = 0) -> subprocess.Popen[str]:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.Popen(
        [sys.executable, str(APPENDER), url, shipment_id, name, mode, str(count)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=REPO,
    )


def tell(proc: subprocess.Popen[str], line: str) -> None:
    stdin: IO[str] | None = proc.stdin
    assert stdin is not None
    stdin.write(line + "\n")
    stdin.flush()


def hear(proc: subprocess.Popen[str]) -> dict[str, Any]:
    assert proc.stdout is not None
    line = proc.stdout.readline()
    if not line:
        raise AssertionError(f"writer process said nothing; stderr: {proc.communicate(timeout=10)[1]}")
    answer: dict[str, Any] = json.loads(line)
    return answer


def finish(proc: subprocess.Popen[str]) -> None:
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err


def assert_contiguous(store: Store, shipment_id: str) -> list[str]:
    """The log is seq 1..n exactly; returns its box ids in seq order."""
    log = store.placements(shipment_id)
    assert [r.seq for r in log] == list(range(1, len(log) + 1))
    box_ids = [r.box_id for r in log]
    assert len(set(box_ids)) == len(box_ids)
    return box_ids


@pytest.fixture
def fresh_url(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[str]:
    """A store URL whose database or schema does not exist yet (for the schema-creation race)."""
    backend = request.param
    if backend == "sqlite":
        yield f"sqlite:///{tmp_path / 'fresh.db'}"
        return
    base: str = request.getfixturevalue("postgres_url")
    schema = f"store_fresh_{uuid.uuid4().hex[:12]}"
    yield f"{base}?schema={schema}"
    with psycopg.connect(base, autocommit=True) as conn:
        conn.execute(f'DROP SCHEMA IF EXISTS "{schema}" CASCADE')


def test_two_processes_on_the_same_seq_one_wins_one_gets_seq_conflict(store: Store, store_url: str) -> None:
    ship = shipment_row()
    store.create_shipment(ship)
    writers = {name: spawn(store_url, ship.id, name, "lockstep") for name in ("a", "b")}
    rounds = 25
    winners: list[str] = []
    try:
        for seq in range(1, rounds + 1):
            for proc in writers.values():  # both are told before either answers: they race
                tell(proc, str(seq))
            answers = {name: hear(proc)["result"] for name, proc in writers.items()}
            assert sorted(answers.values()) == ["seq_conflict", "won"], answers
            winners.append(next(name for name, result in answers.items() if result == "won"))
    finally:
        for proc in writers.values():
            finish(proc)  # closes stdin: the writer's loop ends at EOF
    assert assert_contiguous(store, ship.id) == [f"{w}-{seq}" for seq, w in enumerate(winners, start=1)]


def test_two_processes_racing_with_catch_up_never_duplicate_a_seq(store: Store, store_url: str) -> None:
    ship = shipment_row()
    store.create_shipment(ship)
    per_writer = 40
    writers = {name: spawn(store_url, ship.id, name, "race", per_writer) for name in ("a", "b")}
    for proc in writers.values():
        tell(proc, "go")
    reports = {name: hear(proc) for name, proc in writers.items()}
    for proc in writers.values():
        finish(proc)
    won = {name: set(report["won"]) for name, report in reports.items()}
    assert not won["a"] & won["b"]
    assert won["a"] | won["b"] == set(range(1, 2 * per_writer + 1))
    box_ids = assert_contiguous(store, ship.id)
    assert sorted(box_ids) == sorted(f"{n}-{i}" for n in ("a", "b") for i in range(1, per_writer + 1))
    for name, seqs in won.items():  # each writer's acknowledged seqs hold that writer's boxes
        assert all(box_ids[seq - 1].startswith(f"{name}-") for seq in seqs)


def test_every_acknowledged_append_survives_kill_9(store: Store, store_url: str) -> None:
    ship = shipment_row()
    store.create_shipment(ship)
    writer = spawn(store_url, ship.id, "k", "ack")
    acked: dict[int, str] = {}
    try:
        while len(acked) < 30:
            answer = hear(writer)
            acked[answer["acked"]] = answer["box_id"]
    finally:
        writer.send_signal(signal.SIGKILL)
        writer.communicate(timeout=30)
    assert writer.returncode == -signal.SIGKILL
    reopened = open_store(store_url)
    try:
        box_ids = assert_contiguous(reopened, ship.id)
        assert len(box_ids) >= len(acked)
        for seq, box_id in acked.items():
            assert box_ids[seq - 1] == box_id
    finally:
        reopened.close()


@pytest.mark.parametrize("fresh_url", ["sqlite", "postgres"], indirect=True)
def test_two_processes_creating_the_schema_at_once_both_succeed(fresh_url: str) -> None:
    openers = [spawn(fresh_url, "-", f"o{i}", "open") for i in range(3)]
    for proc in openers:
        tell(proc, "go")
    for proc in openers:
        assert hear(proc) == {"opened": True}
        finish(proc)
    store = open_store(fresh_url)
    try:
        ship = shipment_row()
        store.create_shipment(ship)
        store.append_placement(placement_row(ship.id, 1))
    finally:
        store.close()


def test_threads_sharing_one_store_never_duplicate_a_seq(store_url: str) -> None:
    store = open_store(store_url, pool_size=4)  # fewer connections than threads: they also queue
    ship = shipment_row()
    store.create_shipment(ship)
    threads, per_thread = 8, 10
    won: list[list[int]] = [[] for _ in range(threads)]

    def writer(t: int) -> None:
        last = 0
        for i in range(per_thread):
            while True:
                try:
                    store.append_placement(placement_row(ship.id, last + 1, f"t{t}-{i}"))
                    last += 1
                    won[t].append(last)
                    break
                except SeqConflict:
                    newer = store.placements(ship.id, after_seq=last)
                    last = newer[-1].seq

    errors = run_writers(writer, threads)
    try:
        assert not errors, errors
        all_won = sorted(seq for seqs in won for seq in seqs)
        assert all_won == list(range(1, threads * per_thread + 1))
        box_ids = assert_contiguous(store, ship.id)
        for t, seqs in enumerate(won):
            assert all(box_ids[seq - 1].startswith(f"t{t}-") for seq in seqs)
    finally:
        store.close()


def test_close_racing_appends_loses_no_acknowledged_append(store: Store) -> None:
    ship = shipment_row()
    store.create_shipment(ship)
    acked: list[tuple[int, str]] = []
    refused = threading.Event()
    lock = threading.Lock()

    def writer(t: int) -> None:
        i = 0
        while True:
            with lock:  # seq allocation is the caller's job; here one lock makes it trivially right
                seq = len(acked) + 1
                try:
                    store.append_placement(placement_row(ship.id, seq, f"t{t}-{i}"))
                except ShipmentClosed:
                    refused.set()
                    return
                acked.append((seq, f"t{t}-{i}"))
            i += 1

    workers = [threading.Thread(target=writer, args=(t,)) for t in range(3)]
    for w in workers:
        w.start()
    while len(acked) < 10:
        threading.Event().wait(0.005)
    assert store.close_shipment(ship.tenant, ship.id) is not None
    for w in workers:
        w.join(timeout=60)
    assert refused.is_set()
    log = store.placements(ship.id)
    assert [(r.seq, r.box_id) for r in log] == acked
    with pytest.raises(ShipmentClosed):
        store.append_placement(placement_row(ship.id, len(log) + 1))
