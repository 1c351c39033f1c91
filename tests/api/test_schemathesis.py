"""Schemathesis against /openapi.json of a real server process: bounded, zero 5xx.

The CLI runs its coverage, fuzzing and stateful phases (a few hundred cases, fixed seed) with the
checks that must hold for every answer: no 5xx, documented status codes and content types, and
bodies matching the documented schemas.
"""

from __future__ import annotations

import re
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

from tests.api.helpers import Server

CHECKS = "not_a_server_error,status_code_conformance,content_type_conformance,response_schema_conformance"


def test_schemathesis_finds_no_5xx(db_url: str, start_server: Callable[..., Server], tmp_path: Path) -> None:
    server = start_server(db_url)
    cli = Path(sys.executable).with_name("schemathesis")
    result = subprocess.run(
        [str(cli), "run", f"{server.base}/openapi.json", "-H", "Authorization: Bearer key-a",
         "--checks", CHECKS, "--max-examples", "30", "--seed", "1", "--no-color",
         "--generation-database", "none", "--request-timeout", "30"],
        capture_output=True, text=True, timeout=300, cwd=tmp_path,
    )
    out = result.stdout + result.stderr
    assert result.returncode == 0, out[-6000:]
    generated = re.search(r"(\d+) generated", out)
    assert generated is not None, out[-3000:]
    assert int(generated.group(1)) >= 200, out[-3000:]
    assert " failed" not in out.split("SUMMARY")[-1], out[-3000:]
    assert server.proc.poll() is None
