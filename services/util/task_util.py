"""TaskUtil.hpp: stack sizes, pinned and PSRAM-stack task creation, the (unused) Periodic loop.

ESP-IDF counts stacks in bytes, so `STACK_KB(n)` is n * 1024. A "PSRAM task" is created with
the WithCaps variant (stack in PSRAM, TCB in internal RAM) and must be deleted with
vTaskDeleteWithCaps (firmware-tasks.md section 0).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from emu.freertos import (
    MALLOC_CAP_8BIT,
    MALLOC_CAP_SPIRAM,
    pdPASS,
    vTaskDelayUntil,
    xTaskCreatePinnedToCore,
    xTaskCreatePinnedToCoreWithCaps,
    xTaskGetTickCount,
)

PSRAM_CAPS = MALLOC_CAP_SPIRAM | MALLOC_CAP_8BIT


def STACK_KB(n: int) -> int:
    """Stack size in bytes for n KiB (ESP-IDF stack depths are bytes)."""
    return int(n) * 1024


def CreateTaskPinned(fn: Callable[[Any], None], name: str, stack_bytes: int, arg: Any,
                     prio: int, core: int, out_handle: Any = None) -> bool:
    """xTaskCreatePinnedToCore with the stack in internal RAM; true on success."""
    return xTaskCreatePinnedToCore(fn, name, stack_bytes, arg, prio, out_handle, core) == pdPASS


def CreateTaskPSRAM(fn: Callable[[Any], None], name: str, stack_bytes: int, arg: Any,
                    prio: int, core: int, out_handle: Any = None) -> bool:
    """xTaskCreatePinnedToCoreWithCaps with the stack in PSRAM; true on success."""
    return xTaskCreatePinnedToCoreWithCaps(fn, name, stack_bytes, arg, prio, out_handle, core,
                                           PSRAM_CAPS) == pdPASS


def Periodic(period_ms: int, body: Callable[[], None]) -> None:
    """Run ``body`` every ``period_ms`` with vTaskDelayUntil, for ever (defined, unused)."""
    last = [xTaskGetTickCount()]
    while True:
        body()
        vTaskDelayUntil(last, period_ms)


stack_kb = STACK_KB
create_task_pinned = CreateTaskPinned
create_task_psram = CreateTaskPSRAM
periodic = Periodic
