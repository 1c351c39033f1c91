"""tests/deploy: what a deployment relies on, checked without a Docker engine."""

from __future__ import annotations

import pytest


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "slow: builds a fresh virtual environment (a few minutes); runs in CI")
