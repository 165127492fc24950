"""Shared fixtures: recorded traces of the designed programs (recorded once per session)."""

from __future__ import annotations

import pytest

from emu.trace import record
from tests.trace import programs as P


@pytest.fixture(scope="session")
def small_trace():
    """small_known for 20 ms, recorded in memory: (kernel, trace)."""
    return record(P.small_known, 20)


@pytest.fixture(scope="session")
def periodic_trace():
    return record(P.periodic_with_interference, 39)[1]


@pytest.fixture(scope="session")
def load_trace():
    return record(P.designed_load, 100)[1]


@pytest.fixture(scope="session")
def locks_trace():
    return record(P.designed_locks, 10)[1]
