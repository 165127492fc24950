"""A blocking call inside a critical section, reached only under contention.

``calib`` (core 0) enters the tag spinlock and, inside it, takes the I2C mutex with a timeout;
``odom`` (core 1) holds that mutex for 150 µs at each tick. Nominally ``calib`` comes 500 µs
after the tick and the take succeeds at once; when ``odom`` is late the take would block with
interrupts off (an ESP-IDF assert). The twin takes the mutex before entering the section.
"""

from __future__ import annotations

from typing import Any

from emu.freertos import (
    cpu_us,
    portENTER_CRITICAL,
    portEXIT_CRITICAL,
    portMUX_TYPE,
    vTaskDelay,
    xSemaphoreCreateMutex,
    xSemaphoreGive,
    xSemaphoreTake,
)
from tests.races.zoo._util import spawn

UNTIL_MS = 10.0


def _program(lock_first: bool) -> None:
    bus = xSemaphoreCreateMutex()
    mux = portMUX_TYPE("tag_mux")

    def odom(_: Any) -> None:
        while True:
            vTaskDelay(1)
            xSemaphoreTake(bus, 50)
            cpu_us(150)
            xSemaphoreGive(bus)

    def calib(_: Any) -> None:
        while True:
            vTaskDelay(2)
            cpu_us(500)
            if lock_first:
                xSemaphoreTake(bus, 50)
                portENTER_CRITICAL(mux)
            else:
                portENTER_CRITICAL(mux)
                xSemaphoreTake(bus, 50)  # BUG: may block with interrupts off
            cpu_us(20)
            if lock_first:
                portEXIT_CRITICAL(mux)
                xSemaphoreGive(bus)
            else:
                xSemaphoreGive(bus)
                portEXIT_CRITICAL(mux)

    spawn(odom, "odom", 3, 1)
    spawn(calib, "calib", 1, 0)


def buggy() -> None:
    _program(lock_first=False)


def fixed() -> None:
    _program(lock_first=True)
