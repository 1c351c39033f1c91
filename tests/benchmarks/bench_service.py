"""Benchmark of the HTTP service (a script, not a test): placements/s and p50/p99 latency.

    .venv/bin/python tests/benchmarks/bench_service.py [--backends sqlite,postgres] [--clients 1,8,32]
        [--seconds 8] [--workers 1] [--policy walle]

For each backend it starts a real server process (`python -m service`, access log off) on a fresh
database (SQLite file in a temp dir; PostgreSQL in a fresh schema of database `test`, dropped
after). For each client count, that many concurrent clients each own a shipment (WallE, 80x45x45,
max_containers 16), place boxes of the seed's cut dataset one request at a time (keep-alive
connection) and open a new shipment when one answers no-feasible-position. Latency is measured by
the client from sending a placement request to reading its whole answer; placements/s is the 201s
over the measured wall time, across all shipments. A short warm-up run precedes each level.

Closed loop (default): each client sends its next box as soon as it has the answer, so latency is
clients / throughput (Little's law) once the server is saturated. `--rate R` is open loop: R
placements/s offered in total on a fixed schedule, latency counted from when each request was due.

The load generator is a minimal asyncio HTTP/1.1 client in this process (httpx costs more CPU
per request than the server does, which would measure the client). On a shared 2-core machine the
client and the server compete for the same cores: numbers are honest for this machine, not a
capacity claim.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from training.datasets import cut_episodes  # noqa: E402

PG_BASE = os.environ.get("PACKING_TEST_PG", "postgresql://postgres@127.0.0.1:5432/test")
KEY = "bench-key"
CONTAINER = {"length": 80, "width": 45, "height": 45}


def box_sizes(n: int) -> list[tuple[int, int, int]]:
    sizes: list[tuple[int, int, int]] = []
    for episode in cut_episodes(max(1, n // 300 + 1), seed=123):
        sizes.extend((b.length, b.width, b.height) for b in episode.boxes)
    return sizes


class Conn:
    """One keep-alive HTTP/1.1 connection; request() returns (status, body)."""

    def __init__(self, host: str, port: int):
        self.host, self.port = host, port
        self.reader: asyncio.StreamReader | None = None
        self.writer: asyncio.StreamWriter | None = None

    async def open(self) -> None:
        self.reader, self.writer = await asyncio.open_connection(self.host, self.port)
        sock = self.writer.get_extra_info("socket")
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)

    async def request(self, method: str, path: str, body: dict[str, Any] | None = None) -> tuple[int, bytes]:
        assert self.reader is not None and self.writer is not None
        payload = json.dumps(body).encode() if body is not None else b""
        head = (
            f"{method} {path} HTTP/1.1\r\nHost: {self.host}\r\nAuthorization: Bearer {KEY}\r\n"
            f"Content-Type: application/json\r\nContent-Length: {len(payload)}\r\n\r\n"
        ).encode()
        self.writer.write(head + payload)
        status_line = await self.reader.readline()
        status = int(status_line.split()[1])
        length = 0
        while True:
            line = await self.reader.readline()
            if line in (b"\r\n", b""):
                break
            name, _, value = line.decode("latin-1").partition(":")
            if name.lower() == "content-length":
                length = int(value.strip())
        data = await self.reader.readexactly(length) if length else b""
        return status, data

    async def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
            await self.writer.wait_closed()


@dataclass
class Level:
    latencies: list[float] = field(default_factory=list)
    placed: int = 0
    shipments: int = 0
    errors: dict[int, int] = field(default_factory=dict)
    wall: float = 0.0
    server_cpu: float = 0.0
    """CPU seconds the server process (and its workers) used during the level."""


async def client_loop(host: str, port: int, sizes: list[tuple[int, int, int]], offset: int, deadline: float,
                      level: Level, policy: str, interval: float | None) -> None:
    conn = Conn(host, port)
    await conn.open()
    try:
        sid = None
        n = offset
        due = time.perf_counter()
        while time.perf_counter() < deadline:
            if sid is None:
                status, data = await conn.request(
                    "POST", "/v1/shipments", {"container": CONTAINER, "max_containers": 16, "policy": policy}
                )
                assert status == 201, data
                sid = json.loads(data)["id"]
                level.shipments += 1
            length, width, height = sizes[n % len(sizes)]
            body = {"box_id": f"b{n}", "size": {"length": length, "width": width, "height": height}}
            if interval is not None:
                # open loop: requests are due on a fixed schedule; latency counts from when a request
                # was due, so a slow answer that delays the next send is not hidden
                due += interval
                wait = due - time.perf_counter()
                if wait > 0:
                    await asyncio.sleep(wait)
                t0 = due
            else:
                t0 = time.perf_counter()
            status, data = await conn.request("POST", f"/v1/shipments/{sid}/placements", body)
            level.latencies.append(time.perf_counter() - t0)
            n += 1
            if status == 201:
                level.placed += 1
            elif status == 422 and b"no-feasible-position" in data:
                sid = None
            else:
                level.errors[status] = level.errors.get(status, 0) + 1
    finally:
        await conn.close()


async def run_level(host: str, port: int, clients: int, seconds: float, sizes: list[tuple[int, int, int]],
                    policy: str, rate: float | None = None) -> Level:
    level = Level()
    start = time.perf_counter()
    deadline = start + seconds
    interval = clients / rate if rate else None
    await asyncio.gather(
        *(client_loop(host, port, sizes, i * 7919, deadline, level, policy, interval) for i in range(clients))
    )
    level.wall = time.perf_counter() - start
    return level


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def start_server(
    url: str, workers: int, log_path: Path, settings: dict[str, str] | None = None
) -> tuple[subprocess.Popen[bytes], int]:
    port = free_port()
    env = {k: v for k, v in os.environ.items() if not k.startswith("PACKING_")}
    env.update({"PACKING_DATABASE_URL": url, "PACKING_PORT": str(port), "PACKING_API_KEYS": f"{KEY}:bench",
                "PACKING_WORKERS": str(workers), "PACKING_LOG_LEVEL": "warning", **(settings or {})})
    log = log_path.open("ab")
    proc = subprocess.Popen([sys.executable, "-m", "service"], cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT)
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise SystemExit(f"server exited: {log_path.read_text()[-2000:]}")
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=1) as s:
                s.sendall(b"GET /readyz HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n")
                if s.recv(64).startswith(b"HTTP/1.1 200"):
                    return proc, port
        except OSError:
            pass
        time.sleep(0.1)
    proc.kill()
    raise SystemExit("server did not become ready")


def cpu_seconds(pid: int) -> float:
    """utime + stime of a process and its children (uvicorn workers), from /proc; 0 where unreadable."""
    tick = os.sysconf("SC_CLK_TCK")
    total = 0.0
    todo = [pid]
    while todo:
        p = todo.pop()
        try:
            fields = Path(f"/proc/{p}/stat").read_text().rsplit(")", 1)[1].split()
            total += (int(fields[11]) + int(fields[12])) / tick
            for task in Path(f"/proc/{p}/task").iterdir():
                todo.extend(int(c) for c in (task / "children").read_text().split())
        except (OSError, ValueError, IndexError):
            continue
    return total


def percentile(values: list[float], q: float) -> float:
    if not values:
        return float("nan")
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--backends", default="sqlite,postgres")
    ap.add_argument("--clients", default="1,8,32")
    ap.add_argument("--seconds", type=float, default=8.0, help="measured seconds per level")
    ap.add_argument("--warmup", type=float, default=1.5, help="unmeasured seconds before each level")
    ap.add_argument("--workers", type=int, default=1, help="PACKING_WORKERS of the server")
    ap.add_argument("--policy", default="walle")
    ap.add_argument("--setting", action="append", default=[], metavar="PACKING_X=VALUE",
                    help="a server setting to pass (repeatable), e.g. PACKING_PLACEMENT_THREADS=4")
    ap.add_argument("--rate", type=float, default=None,
                    help="open loop: total placements/s offered, spread over the clients (default: closed loop, "
                         "each client sends its next request as soon as it has the answer)")
    args = ap.parse_args()
    settings = dict(item.split("=", 1) for item in args.setting)
    if any(not key.startswith("PACKING_") for key in settings):
        ap.error("--setting takes PACKING_* settings only")
    sizes = box_sizes(5000)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for backend in args.backends.split(","):
            schema = None
            if backend == "sqlite":
                url = f"sqlite:///{Path(tmp) / 'bench.db'}"
            elif backend == "postgres":
                schema = f"bench_{uuid.uuid4().hex[:10]}"
                url = f"{PG_BASE}?schema={schema}"
            else:
                raise SystemExit(f"unknown backend {backend}")
            proc, port = start_server(url, args.workers, Path(tmp) / f"{backend}.log", settings)
            try:
                for clients in (int(c) for c in args.clients.split(",")):
                    asyncio.run(run_level("127.0.0.1", port, clients, args.warmup, sizes, args.policy, args.rate))
                    cpu0 = cpu_seconds(proc.pid)
                    level = asyncio.run(
                        run_level("127.0.0.1", port, clients, args.seconds, sizes, args.policy, args.rate)
                    )
                    level.server_cpu = cpu_seconds(proc.pid) - cpu0
                    rows.append((backend, clients, level))
                    print(
                        f"{backend:8s} clients={clients:3d} placed={level.placed:6d} "
                        f"rate={level.placed / level.wall:7.1f}/s p50={percentile(level.latencies, 0.5) * 1e3:6.2f}ms "
                        f"p99={percentile(level.latencies, 0.99) * 1e3:6.2f}ms "
                        f"p99.9={percentile(level.latencies, 0.999) * 1e3:6.2f}ms "
                        f"max={max(level.latencies, default=float('nan')) * 1e3:6.2f}ms shipments={level.shipments} "
                        f"server_cpu/placement={level.server_cpu / max(level.placed, 1) * 1e3:.2f}ms "
                        f"errors={level.errors or 0}",
                        flush=True,
                    )
            finally:
                proc.terminate()
                proc.wait(timeout=20)
                if schema is not None:
                    import psycopg

                    with psycopg.connect(PG_BASE, autocommit=True) as conn:
                        conn.execute(f'DROP SCHEMA IF EXISTS "{schema}" CASCADE')
    print()
    mode = f"open loop at {args.rate:g} placements/s offered" if args.rate else "closed loop"
    print(f"workers={args.workers} policy={args.policy} seconds/level={args.seconds} {mode}")
    print("| backend | clients | placements/s | p50 ms | p99 ms | p99.9 ms | max ms | mean ms "
          "| server CPU ms/placement |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for backend, clients, level in rows:
        mean = statistics.fmean(level.latencies) * 1e3 if level.latencies else float("nan")
        print(
            f"| {backend} | {clients} | {level.placed / level.wall:.0f} | {percentile(level.latencies, 0.5) * 1e3:.2f} "
            f"| {percentile(level.latencies, 0.99) * 1e3:.2f} | {percentile(level.latencies, 0.999) * 1e3:.2f} "
            f"| {max(level.latencies, default=float('nan')) * 1e3:.2f} | {mean:.2f} "
            f"| {level.server_cpu / max(level.placed, 1) * 1e3:.2f} |"
        )


if __name__ == "__main__":
    main()
