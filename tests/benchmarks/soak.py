"""Soak run (a script, not a test): many boxes across many shipments against a real server, every log
replayed through the independent checker, memory watched.

    .venv/bin/python tests/benchmarks/soak.py [--backends sqlite,postgres] [--boxes 100000] [--clients 8]

For each backend it starts `python -m service` on a fresh database (as bench_service.py does). Each
client owns one shipment at a time (80x45x45, max_containers 16, the default policy), places the cut
dataset's boxes one request at a time, and when one answers no-feasible-position closes it and opens
the next. Every 201 is kept. At the end every shipment's log (GET /v1/shipments/{id}) is replayed
through tests/checker.py with the boxes as sent, and each acknowledged answer must be its log entry.
The server's RSS (the process and its workers, from /proc) is read when 10 % of the boxes are placed
and at the end. Prints one line per backend; `violations` must be 0 and `rss_ratio` should stay <= 1.2.
tests/api/test_soak_smoke.py runs run_soak on a few hundred boxes.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
import tempfile
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_service import PG_BASE, Conn, box_sizes, start_server  # noqa: E402

from tests.checker import GivenBox, ReplayError, replay  # noqa: E402

CONTAINER = {"length": 80, "width": 45, "height": 45}


@dataclass
class SoakResult:
    placed: int = 0
    shipments: int = 0
    wall: float = 0.0
    rss_at_10: int = 0
    rss_end: int = 0
    violations: list[str] = field(default_factory=list)

    @property
    def rss_ratio(self) -> float:
        return self.rss_end / self.rss_at_10 if self.rss_at_10 else float("nan")


def rss_bytes(pid: int) -> int:
    """VmRSS of a process and its children (uvicorn workers), from /proc."""
    total = 0
    todo = [pid]
    while todo:
        p = todo.pop()
        try:
            for line in Path(f"/proc/{p}/status").read_text().splitlines():
                if line.startswith("VmRSS:"):
                    total += int(line.split()[1]) * 1024
            for task in Path(f"/proc/{p}/task").iterdir():
                todo.extend(int(c) for c in (task / "children").read_text().split())
        except (OSError, ValueError):
            continue
    return total


@dataclass
class _Shared:
    target: int
    pid: int
    result: SoakResult
    sent: dict[str, dict[str, tuple[int, int, int]]] = field(default_factory=dict)
    """shipment id -> box_id -> size as sent."""
    acknowledged: dict[str, dict[str, Any]] = field(default_factory=dict)
    """shipment id -> box_id -> the 201 body."""


async def _client(port: int, sizes: list[tuple[int, int, int]], offset: int, shared: _Shared) -> None:
    conn = Conn("127.0.0.1", port)
    await conn.open()
    try:
        sid: str | None = None
        n = offset
        while shared.result.placed < shared.target:
            if sid is None:
                status, data = await conn.request("POST", "/v1/shipments", {"container": CONTAINER})
                assert status == 201, data
                sid = str(json.loads(data)["id"])
                shared.result.shipments += 1
                shared.sent[sid] = {}
                shared.acknowledged[sid] = {}
            length, width, height = sizes[n % len(sizes)]
            box_id = f"c{offset}-{n}"
            body = {"box_id": box_id, "size": {"length": length, "width": width, "height": height}}
            status, data = await conn.request("POST", f"/v1/shipments/{sid}/placements", body)
            n += 1
            if status == 201:
                shared.sent[sid][box_id] = (length, width, height)
                shared.acknowledged[sid][box_id] = json.loads(data)
                shared.result.placed += 1
                if not shared.result.rss_at_10 and shared.result.placed >= shared.target // 10:
                    shared.result.rss_at_10 = rss_bytes(shared.pid)
            elif status == 422 and b"no-feasible-position" in data:
                status, data = await conn.request("POST", f"/v1/shipments/{sid}/close")
                assert status == 200, data
                sid = None
            else:
                raise AssertionError(f"placement answered {status}: {data[:300]!r}")
    finally:
        await conn.close()


async def _check(port: int, shared: _Shared) -> None:
    conn = Conn("127.0.0.1", port)
    await conn.open()
    try:
        for sid, sent in shared.sent.items():
            status, data = await conn.request("GET", f"/v1/shipments/{sid}")
            assert status == 200, data
            body = json.loads(data)
            log = body["placements"]
            boxes = [GivenBox(*sent[p["box_id"]]) for p in log]
            placements = [
                (p["container"], p["position"]["x"], p["position"]["y"], p["position"]["z"],
                 p["extent"]["x"], p["extent"]["y"], p["extent"]["z"])
                for p in log
            ]
            try:
                replay((CONTAINER["length"], CONTAINER["width"], CONTAINER["height"]), placements,
                       support=body["support"], max_containers=body["max_containers"], boxes=boxes)
            except ReplayError as exc:
                shared.result.violations.append(f"{sid}: {exc}")
            by_box = {p["box_id"]: p for p in log}
            for box_id, answer in shared.acknowledged[sid].items():
                if by_box.get(box_id) != answer:
                    shared.result.violations.append(f"{sid}: acknowledged {box_id} is not its log entry")
            if len(log) != len(sent):
                shared.result.violations.append(f"{sid}: {len(log)} logged, {len(sent)} acknowledged")
    finally:
        await conn.close()


def run_soak(url: str, boxes: int, clients: int = 8, workers: int = 1, log_path: Path | None = None) -> SoakResult:
    """Start a server on `url`, place `boxes` boxes with `clients` clients, check every log."""
    with tempfile.TemporaryDirectory() as tmp:
        proc, port = start_server(url, workers, log_path or Path(tmp) / "soak.log")
        try:
            shared = _Shared(target=boxes, pid=proc.pid, result=SoakResult())
            sizes = box_sizes(5000)
            started = time.perf_counter()

            async def load() -> None:
                await asyncio.gather(*(_client(port, sizes, c * 7919, shared) for c in range(clients)))

            asyncio.run(load())
            shared.result.wall = time.perf_counter() - started
            shared.result.rss_end = rss_bytes(proc.pid)
            asyncio.run(_check(port, shared))
            return shared.result
        finally:
            proc.terminate()
            proc.wait(timeout=30)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--backends", default="sqlite,postgres")
    ap.add_argument("--boxes", type=int, default=100_000)
    ap.add_argument("--clients", type=int, default=8)
    ap.add_argument("--workers", type=int, default=1)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        for backend in args.backends.split(","):
            schema = None
            if backend == "sqlite":
                url = f"sqlite:///{Path(tmp) / 'soak.db'}"
            else:
                schema = f"soak_{uuid.uuid4().hex[:10]}"
                url = f"{PG_BASE}?schema={schema}"
            try:
                r = run_soak(url, args.boxes, args.clients, args.workers, Path(tmp) / f"{backend}.log")
            finally:
                if schema is not None:
                    import psycopg

                    with psycopg.connect(PG_BASE, autocommit=True) as conn:
                        conn.execute(f'DROP SCHEMA IF EXISTS "{schema}" CASCADE')
            print(
                f"{backend:8s} placed={r.placed} shipments={r.shipments} wall={r.wall:.1f}s "
                f"rate={r.placed / r.wall:.0f}/s rss_at_10%={r.rss_at_10 / 2**20:.1f}MiB "
                f"rss_end={r.rss_end / 2**20:.1f}MiB rss_ratio={r.rss_ratio:.3f} violations={len(r.violations)}",
                flush=True,
            )
            for v in r.violations[:10]:
                print("  ", v)


if __name__ == "__main__":
    main()
