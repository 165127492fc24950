"""Unbounded priority inversion through a binary semaphore used as a lock.

On core 1: ``logger`` (priority 1) takes the SD-card lock at 1 ms for 1.5 ms; ``control``
(priority 5) needs it at 2 ms; ``planner`` (priority 3) starts 20 ms of work at 3 ms. Nominally
the logger is done by 2.5 ms. A logger held past 3 ms is preempted by the planner, and control
waits for the whole 20 ms: a binary semaphore has no priority inheritance. The twin uses a mutex.
"""

from __future__ import annotations

from typing import Any

from emu.freertos import (
    cpu_us,
    portMAX_DELAY,
    vTaskDelay,
    xSemaphoreCreateBinary,
    xSemaphoreCreateMutex,
    xSemaphoreGive,
    xSemaphoreTake,
)
from tests.races.zoo._util import spawn

UNTIL_MS = 30.0


def _program(mutex: bool) -> None:
    if mutex:
        sd = xSemaphoreCreateMutex()
    else:
        sd = xSemaphoreCreateBinary()
        xSemaphoreGive(sd)

    def logger(_: Any) -> None:
        vTaskDelay(1)
        xSemaphoreTake(sd, portMAX_DELAY)
        cpu_us(1500)  # write a log block
        xSemaphoreGive(sd)
        while True:
            vTaskDelay(1000)

    def control(_: Any) -> None:
        vTaskDelay(2)
        xSemaphoreTake(sd, portMAX_DELAY)
        cpu_us(100)
        xSemaphoreGive(sd)
        while True:
            vTaskDelay(1000)

    def planner(_: Any) -> None:
        vTaskDelay(3)
        cpu_us(20_000)
        while True:
            vTaskDelay(1000)

    spawn(logger, "logger", 1, 1)
    spawn(control, "control", 5, 1)
    spawn(planner, "planner", 3, 1)


def buggy() -> None:
    _program(mutex=False)


def fixed() -> None:
    _program(mutex=True)
