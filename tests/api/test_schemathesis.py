"""Schemathesis `--checks all` against /openapi.json of a real server process, on both backends:
zero failures.

The CLI runs its coverage, fuzzing and stateful phases (about a thousand cases, fixed seed; the
stateful phase follows the schema's links from a created shipment to every operation on it) with
every check: no 5xx, documented status codes, content types, headers and bodies, schema-valid data
accepted and schema-invalid data refused, unsupported methods answered 405 with Allow, missing auth
refused, deleted resources gone. Two settings (schemathesis.toml, written here):
- positive_data_acceptance expects 422 too: a schema-valid request may break a rule no schema can
  state (a box larger than its container, no feasible position, a model for a heuristic policy).
  The check of tests/api/schemathesis_hooks.py keeps the point: such a request is never refused as
  malformed (validation-error), save for a box_id listed twice in one request.
- GET /v1/shipments may answer 400 to a schema-valid `cursor`: a cursor is opaque, only one this
  service issued is valid.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

from tests.api.helpers import ROOT, Server

CONFIG = """
[checks.positive_data_acceptance]
expected-statuses = ["2xx", "401", "403", "404", "409", "422", "429"]

[[operations]]
include-name = "GET /v1/shipments"
checks.positive_data_acceptance.expected-statuses = ["2xx", "400", "401", "403", "404"]
"""


def test_schemathesis_checks_all_find_nothing(db_url: str, start_server: Callable[..., Server], tmp_path: Path) -> None:
    server = start_server(db_url)
    (tmp_path / "schemathesis.toml").write_text(CONFIG)
    cli = Path(sys.executable).with_name("schemathesis")
    env = {**os.environ, "PYTHONPATH": str(ROOT), "SCHEMATHESIS_HOOKS": "tests.api.schemathesis_hooks"}
    result = subprocess.run(
        [str(cli), "run", f"{server.base}/openapi.json", "-H", "Authorization: Bearer key-a",
         "--checks", "all", "--max-examples", "40", "--seed", "1", "--no-color",
         "--generation-database", "none", "--request-timeout", "30"],
        capture_output=True, text=True, timeout=300, cwd=tmp_path, env=env,
    )
    out = result.stdout + result.stderr
    assert result.returncode == 0, out[-6000:]
    generated = re.search(r"(\d+) generated", out)
    assert generated is not None, out[-3000:]
    assert int(generated.group(1)) >= 500, out[-3000:]
    summary = out.split("SUMMARY")[-1]
    assert " failed" not in summary and "failure" not in summary, out[-3000:]
    assert server.proc.poll() is None
