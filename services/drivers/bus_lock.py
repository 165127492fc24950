"""I2C_LOCK / I2C_UNLOCK of the firmware's BusLocks.hpp over a FreeRTOS mutex handle.

A null handle means "no locking" (the helpers return true), as in the firmware. The drivers take
any object with `lock(timeout_ms) -> bool` and `unlock()`; services may pass their own.
"""

from __future__ import annotations

from typing import Any

from emu.freertos import pdMS_TO_TICKS, pdTRUE, portMAX_DELAY, xSemaphoreGive, xSemaphoreTake


class BusLock:
    """The I2C mutex helpers around `handle` (None: lock always succeeds)."""

    def __init__(self, handle: Any = None) -> None:
        self.handle = handle

    def lock(self, timeout_ms: int | None = None) -> bool:
        """I2C_LOCK(timeout_ms); None waits forever."""
        h = self.handle
        if h is None:
            return True
        ticks = portMAX_DELAY if timeout_ms is None else pdMS_TO_TICKS(timeout_ms)
        return xSemaphoreTake(h, ticks) == pdTRUE

    def unlock(self) -> None:
        """I2C_UNLOCK()."""
        if self.handle is not None:
            xSemaphoreGive(self.handle)
