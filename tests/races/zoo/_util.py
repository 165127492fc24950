"""Helpers shared by the bug-zoo programs: task creation and a per-run result dict."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from emu.freertos import xTaskCreatePinnedToCore
from emu.kernel import Kernel, current_kernel


def spawn(fn: Callable[[Any], None], name: str, prio: int, core: int, arg: Any = None) -> Any:
    """Create a task pinned to ``core``; returns its handle."""
    h: list[Any] = [None]
    xTaskCreatePinnedToCore(fn, name, 4096, arg, prio, h, core)
    return h[0]


def out() -> dict[str, Any]:
    """The running program's result dict (``k.hw["zoo"]``), read by the checks after the run."""
    return current_kernel().hw.setdefault("zoo", {})


def result(k: Kernel) -> dict[str, Any]:
    """The result dict of a finished run."""
    return k.hw.get("zoo", {})
