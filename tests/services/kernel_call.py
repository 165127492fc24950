"""Run a plain function inside an emulated task (port code charges CPU cost and takes locks)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from emu import Kernel
from emu.freertos import vTaskDelete


def in_kernel(fn: Callable[[], Any], until_ms: float = 60000) -> Any:
    """fn's result, run in app_main; an exception inside fails with the kernel's finding."""
    box: dict[str, Any] = {}

    def app() -> None:
        box["r"] = fn()
        vTaskDelete(None)

    k = Kernel(seed=0)
    k.run(app, until_ms=until_ms)
    if "r" not in box:
        raise AssertionError("\n".join(str(f) for f in k.findings) or "task did not finish")
    return box["r"]
