"""Fixtures of the engine tests: the numba kernels are compiled (or loaded from cache) once."""

from __future__ import annotations

import pytest

from service.engine import warm_up


@pytest.fixture(scope="session", autouse=True)
def _warm_kernels() -> None:
    # compile time would otherwise land inside the first hypothesis example
    warm_up()
