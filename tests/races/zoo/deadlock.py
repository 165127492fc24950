"""A real deadlock: ``lidar`` holds the I2C bus mutex while it waits for ``odom``'s notification.

``odom`` (core 0) samples the bus at the tick and then notifies ``lidar``; ``lidar`` (core 1)
takes the bus 300 µs after the tick and waits for the notification while holding it. Nominally
the notification is already pending; if ``odom`` is late, each waits for ever on the other (a
mutex and a notification: no lock-order cycle to predict it). The twin waits before locking.
"""

from __future__ import annotations

from typing import Any

from emu.freertos import (
    cpu_us,
    pdTRUE,
    portMAX_DELAY,
    ulTaskNotifyTake,
    vTaskDelay,
    vTaskDelete,
    xSemaphoreCreateMutex,
    xSemaphoreGive,
    xSemaphoreTake,
    xTaskNotifyGive,
)
from tests.races.zoo._util import spawn

UNTIL_MS = 12.0


def _program(wait_first: bool) -> None:
    bus = xSemaphoreCreateMutex()
    lidar_h: list[Any] = [None]

    def odom(_: Any) -> None:
        while True:
            vTaskDelay(2)
            xSemaphoreTake(bus, portMAX_DELAY)
            cpu_us(100)  # read the IMU FIFO
            xSemaphoreGive(bus)
            xTaskNotifyGive(lidar_h[0])

    def lidar(_: Any) -> None:
        while True:
            vTaskDelay(2)
            cpu_us(300)
            if wait_first:
                ulTaskNotifyTake(pdTRUE, portMAX_DELAY)
            xSemaphoreTake(bus, portMAX_DELAY)
            if not wait_first:
                ulTaskNotifyTake(pdTRUE, portMAX_DELAY)  # BUG: waits holding the bus
            cpu_us(200)
            xSemaphoreGive(bus)

    lidar_h[0] = spawn(lidar, "lidar", 2, 1)
    spawn(odom, "odom", 3, 0)
    vTaskDelete(None)


def buggy() -> None:
    _program(wait_first=False)


def fixed() -> None:
    _program(wait_first=True)
