"""Helpers shared by the API tests: real server processes, request shortcuts, problem assertions."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx

ROOT = Path(__file__).resolve().parents[2]
KEYS = "key-a:tenant-a,key-b:tenant-b"
AUTH_A = {"Authorization": "Bearer key-a"}
AUTH_B = {"Authorization": "Bearer key-b"}
CONTAINER = {"length": 80, "width": 45, "height": 45}


def wait_ready(status: Callable[[], int], timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            if status() == 200:
                return
        except httpx.HTTPError:
            pass
        time.sleep(0.05)
    raise AssertionError("service did not become ready")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class Server:
    proc: subprocess.Popen[bytes]
    base: str
    log_path: Path

    def kill9(self) -> None:
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(timeout=10)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=10)

    def log(self) -> str:
        return self.log_path.read_text(errors="replace")


def launch(
    url: str, log_path: Path, argv: list[str] | None = None, cwd: Path = ROOT, **env: str
) -> Server:
    """Start `python -m service` (or argv) on a free port and wait until /readyz answers 200."""
    port = free_port()
    full_env = {k: v for k, v in os.environ.items() if not k.startswith("PACKING_")}
    full_env.update(
        {
            "PACKING_DATABASE_URL": url,
            "PACKING_PORT": str(port),
            "PACKING_HOST": "127.0.0.1",
            "PACKING_API_KEYS": KEYS,
            "PACKING_MODELS_DIR": str(log_path.parent / "no-models"),
            "PACKING_LOG_LEVEL": "warning",
        }
    )
    full_env.update(env)
    log_file = log_path.open("ab")
    command = argv or [sys.executable, "-m", "service"]
    proc = subprocess.Popen(command, cwd=cwd, env=full_env, stdout=log_file, stderr=subprocess.STDOUT)
    server = Server(proc, f"http://127.0.0.1:{port}", log_path)

    def ready() -> int:
        if proc.poll() is not None:
            raise AssertionError(f"server exited with {proc.returncode}:\n{server.log()}")
        return httpx.get(server.base + "/readyz", timeout=2).status_code

    try:
        wait_ready(ready, timeout=90)
    except BaseException:
        server.stop()
        raise
    return server


def new_shipment(c: Any, headers: dict[str, str] | None = None, **fields: Any) -> dict[str, Any]:
    body: dict[str, Any] = {"container": CONTAINER, **fields}
    r = c.post("/v1/shipments", json=body, headers=headers if headers is not None else AUTH_A)
    assert r.status_code == 201, r.text
    result: dict[str, Any] = r.json()
    return result


def assert_problem(r: httpx.Response, status: int, type_suffix: str | None = None) -> dict[str, Any]:
    """An RFC 9457 answer: the status, problem+json, and type/title/status/detail."""
    assert r.status_code == status, r.text
    assert r.headers["content-type"].startswith("application/problem+json"), r.headers
    body: dict[str, Any] = r.json()
    assert set(body) >= {"type", "title", "status", "detail"}, body
    assert body["status"] == status
    assert body["type"].startswith("https://packing.example/problems/")
    assert isinstance(body["detail"], str) and body["detail"]
    if type_suffix is not None:
        assert body["type"].endswith(type_suffix), body
    return body


def concurrently(server: Server, n: int, send: Callable[[httpx.Client], httpx.Response]) -> list[httpx.Response]:
    """`send` from n clients of their own at once (a barrier releases them together); every answer."""
    barrier = threading.Barrier(n)
    answers: list[httpx.Response] = []
    lock = threading.Lock()

    def one() -> None:
        with httpx.Client(base_url=server.base, headers=AUTH_A, timeout=60) as own:
            barrier.wait()
            r = send(own)
            with lock:
                answers.append(r)

    threads = [threading.Thread(target=one) for _ in range(n)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return answers
