"""The soak script (tests/benchmarks/soak.py) in small: a few hundred boxes through a real server on
each backend, every log replayed through the independent checker, every acknowledged answer in its log."""

from __future__ import annotations

import sys
from pathlib import Path

from tests.api.helpers import ROOT

sys.path.insert(0, str(ROOT / "tests" / "benchmarks"))

import soak


def test_a_small_soak_has_no_violations(db_url: str, tmp_path: Path) -> None:
    result = soak.run_soak(db_url, boxes=400, clients=4, log_path=tmp_path / "soak.log")
    assert result.placed >= 400 and result.shipments >= 4
    assert result.violations == []
    assert result.rss_at_10 > 0 and result.rss_end > 0
