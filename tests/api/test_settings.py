"""Settings from PACKING_* variables; API key parsing; a bad setting stops the start clearly."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
from pydantic import ValidationError

from service.settings import OPEN_TENANT, Settings, parse_api_keys
from tests.api.helpers import ROOT


def test_defaults(monkeypatch: pytest.MonkeyPatch) -> None:
    for name in [n for n in os.environ if n.startswith("PACKING_")]:
        monkeypatch.delenv(name)
    s = Settings()
    assert (s.host, s.port, s.workers) == ("127.0.0.1", 8000, 1)
    assert s.database_url == "sqlite:///packing.db"
    assert (s.max_body_bytes, s.max_side, s.max_cells, s.max_containers) == (65536, 2000, 4_000_000, 64)
    assert s.open_mode and s.tenants_by_key == {}
    assert OPEN_TENANT == "default"


def test_environment_prefix(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("PACKING_PORT", "9123")
    monkeypatch.setenv("PACKING_WORKERS", "3")
    monkeypatch.setenv("PACKING_DATABASE_URL", "postgresql://u@h/db")
    monkeypatch.setenv("PACKING_API_KEYS", " k1 : tenant-a , k2:tenant-b,")
    monkeypatch.setenv("PACKING_MAX_SIDE", "500")
    s = Settings()
    assert (s.port, s.workers, s.database_url, s.max_side) == (9123, 3, "postgresql://u@h/db", 500)
    assert s.tenants_by_key == {"k1": "tenant-a", "k2": "tenant-b"}
    assert not s.open_mode


def test_the_plain_placements_lane_has_at_least_one_thread(monkeypatch: pytest.MonkeyPatch) -> None:
    for name in [n for n in os.environ if n.startswith("PACKING_")]:
        monkeypatch.delenv(name)
    assert Settings().placement_lane_threads is None  # the app's default for the store it opens
    monkeypatch.setenv("PACKING_PLACEMENT_LANE_THREADS", "3")
    assert Settings().placement_lane_threads == 3
    monkeypatch.setenv("PACKING_PLACEMENT_LANE_THREADS", "0")
    with pytest.raises(ValidationError):
        Settings()


@pytest.mark.parametrize("value", ["k1", ":t", "k1:", "k1:a,k1:b", "k1:a,nocolon"])
def test_malformed_api_keys_are_refused(value: str) -> None:
    with pytest.raises(ValueError):
        parse_api_keys(value)
    with pytest.raises(ValidationError):
        Settings(api_keys=value)


def test_keys_may_contain_colons_in_the_tenant_part() -> None:
    assert parse_api_keys("k:a:b") == {"k": "a:b"}


def test_bad_settings_exit_with_status_2() -> None:
    env = {"PATH": "/usr/bin:/bin", "PACKING_API_KEYS": "nocolon", "PACKING_PORT": "1"}
    r = subprocess.run([sys.executable, "-m", "service"], cwd=ROOT, env=env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert "PACKING_API_KEYS" in r.stderr


def test_help() -> None:
    r = subprocess.run([sys.executable, "-m", "service", "--help"], cwd=ROOT, capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0 and "PACKING_DATABASE_URL" in r.stdout
