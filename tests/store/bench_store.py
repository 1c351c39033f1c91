"""Store benchmark: appends per second and p50 / p99 latency at 1, 8 and 32 concurrent clients.

    .venv/bin/python tests/store/bench_store.py [--seconds 3] [--postgres URL] [--clients 1 8 32]

Each client is a thread with its own shipment (the issue's "across shipments" case) and runs what
the API runs per placement request: get_shipment, placements(after_seq=last), append_placement.
Printed per backend and client count: requests/s and p50 / p99 milliseconds of the whole request and
of append_placement alone. SQLite uses a fresh file in a temporary folder; PostgreSQL a fresh schema,
dropped afterwards. A script, never a timed test: it asserts nothing. The floor under every durable
append is one fsync; the script measures the disk's fdatasync first so the numbers can be read
against it. On a shared machine, quote medians of several runs.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import threading
import time
import uuid
from pathlib import Path

import numpy as np
import psycopg

from service.store import Store, open_store
from tests.store.factories import placement_row, shipment_row


def fdatasync_ms(folder: Path, n: int = 100) -> float:
    """Median milliseconds of a 4 KiB write + fdatasync in `folder`."""
    path = folder / "fsync.probe"
    fd = os.open(path, os.O_WRONLY | os.O_CREAT, 0o600)
    times = []
    try:
        for i in range(n):
            t = time.perf_counter()
            os.pwrite(fd, b"x" * 4096, (i % 16) * 4096)
            os.fdatasync(fd)
            times.append(time.perf_counter() - t)
    finally:
        os.close(fd)
        path.unlink()
    return statistics.median(times) * 1e3


def run(store: Store, clients: int, seconds: float) -> dict[str, float]:
    ships = [shipment_row(tenant="bench") for _ in range(clients)]
    for ship in ships:
        store.create_shipment(ship)
    request_s: list[list[float]] = [[] for _ in range(clients)]
    append_s: list[list[float]] = [[] for _ in range(clients)]
    start = threading.Barrier(clients + 1)
    stop = threading.Event()

    def client(c: int) -> None:
        ship, last = ships[c], 0
        start.wait()
        while not stop.is_set():
            t0 = time.perf_counter()
            store.get_shipment(ship.tenant, ship.id)
            last += len(store.placements(ship.id, after_seq=last))
            t1 = time.perf_counter()
            store.append_placement(placement_row(ship.id, last + 1, f"box-{last + 1}"))
            t2 = time.perf_counter()
            last += 1
            request_s[c].append(t2 - t0)
            append_s[c].append(t2 - t1)

    threads = [threading.Thread(target=client, args=(c,)) for c in range(clients)]
    for t in threads:
        t.start()
    start.wait()
    began = time.perf_counter()
    time.sleep(seconds)
    stop.set()
    for t in threads:
        t.join()
    elapsed = time.perf_counter() - began
    req = np.array([x for xs in request_s for x in xs]) * 1e3
    app = np.array([x for xs in append_s for x in xs]) * 1e3
    return {
        "rate": len(req) / elapsed,
        "req_p50": float(np.percentile(req, 50)),
        "req_p99": float(np.percentile(req, 99)),
        "app_p50": float(np.percentile(app, 50)),
        "app_p99": float(np.percentile(app, 99)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=3.0)
    parser.add_argument("--clients", type=int, nargs="+", default=[1, 8, 32])
    parser.add_argument("--postgres", default="postgresql://postgres@127.0.0.1:5432/test")
    parser.add_argument("--pool-size", type=int, default=8)
    args = parser.parse_args()

    with tempfile.TemporaryDirectory(dir=Path.cwd()) as tmp:
        folder = Path(tmp)
        print(f"fdatasync (4 KiB) median: {fdatasync_ms(folder):.2f} ms in {folder.parent}")
        schema = f"store_bench_{uuid.uuid4().hex[:12]}"
        backends = {
            "sqlite": f"sqlite:///{folder / 'bench.db'}",
            "postgres": f"{args.postgres}?schema={schema}",
        }
        print(f"pool_size={args.pool_size}, {args.seconds:g} s per row")
        print("| backend | clients | requests/s | request p50 ms | request p99 ms | append p50 ms | append p99 ms |")
        print("|---|---|---|---|---|---|---|")
        try:
            for name, url in backends.items():
                store = open_store(url, pool_size=args.pool_size)
                try:
                    for clients in args.clients:
                        r = run(store, clients, args.seconds)
                        print(
                            f"| {name} | {clients} | {r['rate']:.0f} | {r['req_p50']:.2f} | {r['req_p99']:.2f} "
                            f"| {r['app_p50']:.2f} | {r['app_p99']:.2f} |",
                            flush=True,
                        )
                finally:
                    store.close()
        finally:
            with psycopg.connect(args.postgres, autocommit=True) as conn:
                conn.execute(f'DROP SCHEMA IF EXISTS "{schema}" CASCADE')


if __name__ == "__main__":
    main()
