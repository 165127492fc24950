"""Fix h14's config mutex: the serial shell and the config portal edit and save under it.

H14 (firmware-locking.md): the portal copies the running config, saves all four files and
assigns the copy in async_tcp, while the serial shell in loopTask edits the same config in
place and saves it; nothing orders them, so two saves interleave file by file and the last
writer of each file wins (a portal change that answered "saved" can be overwritten by the
shell's older copy, and the next boot runs without it). The firmware has no such lock: in the
faithful build `ConfigLock` does nothing; with fix ``h14`` it is one FreeRTOS mutex, created at
its first use, held across each whole edit-and-save.
"""

from __future__ import annotations

from typing import Any

from emu.freertos import portMAX_DELAY, xSemaphoreCreateMutex, xSemaphoreGive, xSemaphoreTake


class ConfigLock:
    """``with lock:`` around a config edit and its save (a no-op unless ``enabled``)."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled
        self.mtx: Any = None

    def __enter__(self) -> ConfigLock:
        if self.enabled:
            if self.mtx is None:
                self.mtx = xSemaphoreCreateMutex()
                self.mtx.name = "cfgMtx (fix h14)"
            xSemaphoreTake(self.mtx, portMAX_DELAY)
        return self

    def __exit__(self, *exc: object) -> None:
        if self.enabled:
            xSemaphoreGive(self.mtx)


NO_LOCK = ConfigLock(False)
"""The faithful build's (absent) lock."""
