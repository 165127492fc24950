"""Shared helpers for the kernel tests."""

from __future__ import annotations

from collections.abc import Callable

import pytest

from emu import Kernel


def run(app_main: Callable[[], None], until_ms: float | None = 100, **kw) -> Kernel:
    """Run ``app_main`` on a fresh kernel and return the kernel."""
    k = Kernel(**kw)
    k.run(app_main, until_ms=until_ms)
    return k


@pytest.fixture
def runk():
    return run
