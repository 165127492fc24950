"""AB/BA lock order: ``odom`` takes bus then cfg, ``web`` takes cfg then bus.

Nominally they never overlap (``web`` runs 500 µs after the tick, ``odom`` holds both for
100 µs), so no run deadlocks, yet lockdep sees both orders in one run. Held long enough in
the wrong place they do deadlock (the wait-for detector's case). The twin takes bus first
everywhere.
"""

from __future__ import annotations

from typing import Any

from emu.freertos import (
    cpu_us,
    portMAX_DELAY,
    vTaskDelay,
    xSemaphoreCreateMutex,
    xSemaphoreGive,
    xSemaphoreTake,
)
from tests.races.zoo._util import spawn

UNTIL_MS = 10.0


def _program(consistent: bool) -> None:
    bus = xSemaphoreCreateMutex()
    cfg = xSemaphoreCreateMutex()

    def odom(_: Any) -> None:
        while True:
            vTaskDelay(2)
            xSemaphoreTake(bus, portMAX_DELAY)
            cpu_us(50)
            xSemaphoreTake(cfg, portMAX_DELAY)
            cpu_us(50)
            xSemaphoreGive(cfg)
            xSemaphoreGive(bus)

    def web(_: Any) -> None:
        first, second = (bus, cfg) if consistent else (cfg, bus)
        while True:
            vTaskDelay(2)
            cpu_us(500)
            xSemaphoreTake(first, portMAX_DELAY)
            cpu_us(50)
            xSemaphoreTake(second, portMAX_DELAY)
            cpu_us(50)
            xSemaphoreGive(second)
            xSemaphoreGive(first)

    spawn(odom, "odom", 3, 1)
    spawn(web, "web", 2, 0)


def buggy() -> None:
    _program(consistent=False)


def fixed() -> None:
    _program(consistent=True)
