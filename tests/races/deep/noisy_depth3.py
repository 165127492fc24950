"""A depth-3 bug among noise: two updates of a counter lost out of three.

``a`` (core 0) and ``b`` (core 1) read the counter just before ``c`` (core 1, higher priority)
wakes at 2 ms and increments it. The count ends at 1 only if both ``a`` and ``b`` are held
between their read and their write until ``c`` is done: two holds, so depth 3. Two background
tasks (one per core) work on objects of their own, adding a hundred choice points that share
nothing with the counter.
"""

from __future__ import annotations

from emu.freertos import (
    cpu_us,
    portMAX_DELAY,
    vTaskDelay,
    vTaskDelete,
    vTaskPrioritySet,
    xQueueCreate,
    xQueueReceive,
    xQueueSend,
    xSemaphoreCreateMutex,
    xSemaphoreGive,
    xSemaphoreTake,
)
from emu.shared import Shared
from tests.races.zoo._util import out, result, spawn

UNTIL_MS = 30


def _program(noise: bool, atomic: bool):
    def app_main() -> None:
        vTaskPrioritySet(None, 20)
        count = Shared("count", 0)
        lock = xSemaphoreCreateMutex()
        out()["count"] = count

        def inc(lead_us: int) -> None:
            if atomic:
                xSemaphoreTake(lock, portMAX_DELAY)
            v = count.get()
            cpu_us(10)
            count.set(v + 1)
            if atomic:
                xSemaphoreGive(lock)

        def a(_: object) -> None:
            vTaskDelay(1)
            cpu_us(900)
            inc(0)
            vTaskDelete(None)

        def b(_: object) -> None:
            vTaskDelay(1)
            cpu_us(850)
            inc(0)
            vTaskDelete(None)

        def c(_: object) -> None:
            vTaskDelay(2)
            inc(0)
            vTaskDelete(None)

        def noise_task(core: object) -> None:  # its own mutex, its own queue: shares nothing
            m = xSemaphoreCreateMutex()
            q = xQueueCreate(4, 0)
            buf = [None]
            for i in range(25):
                xSemaphoreTake(m, portMAX_DELAY)
                cpu_us(20)
                xSemaphoreGive(m)
                xQueueSend(q, i, 0)
                xQueueReceive(q, buf, 0)
                vTaskDelay(1)
            vTaskDelete(None)

        spawn(a, "a", 5, 0)
        spawn(b, "b", 4, 1)
        spawn(c, "c", 6, 1)
        if noise:
            spawn(noise_task, "noise0", 3, 0, 0)
            spawn(noise_task, "noise1", 3, 1, 1)
        vTaskDelete(None)
    return app_main


buggy = _program(noise=True, atomic=False)
quiet = _program(noise=False, atomic=False)
fixed = _program(noise=True, atomic=True)


def check(k: object) -> None:
    n = result(k)["count"].peek()  # type: ignore[arg-type]
    assert n >= 2, f"count = {n}: two of three increments lost"
