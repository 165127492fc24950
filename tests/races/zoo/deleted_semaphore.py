"""Use of a deleted semaphore: the sleep path deletes the I2C mutex while ``odom`` may use it.

``sleep`` (core 0) sets ``stopping`` at 2 ms and deletes the mutex 200 µs later (main.cpp's
stop-I2C path); ``odom`` (core 1) checks ``stopping`` 800 µs after each tick and then takes the
mutex. Nominally its check comes before the flag and its take long before the delete; an odom
held between the two uses the deleted handle. The twin has odom acknowledge before the delete.
"""

from __future__ import annotations

from typing import Any

from emu.freertos import (
    cpu_us,
    pdTRUE,
    portMAX_DELAY,
    ulTaskNotifyTake,
    vSemaphoreDelete,
    vTaskDelay,
    vTaskDelete,
    xSemaphoreCreateMutex,
    xSemaphoreGive,
    xSemaphoreTake,
    xTaskGetCurrentTaskHandle,
    xTaskNotifyGive,
)
from emu.shared import Shared
from tests.races.zoo._util import spawn

UNTIL_MS = 8.0


def buggy() -> None:
    bus = xSemaphoreCreateMutex()
    stopping = Shared("stopping", False)

    def odom(_: Any) -> None:
        while True:
            vTaskDelay(1)
            cpu_us(800)
            if stopping.get():
                vTaskDelete(None)
            xSemaphoreTake(bus, portMAX_DELAY)
            cpu_us(50)
            xSemaphoreGive(bus)

    def sleep(_: Any) -> None:
        vTaskDelay(2)
        stopping.set(True)
        cpu_us(200)
        vSemaphoreDelete(bus)  # BUG: odom may be past its check
        vTaskDelete(None)

    spawn(odom, "odom", 3, 1)
    spawn(sleep, "sleep", 2, 0)


def fixed() -> None:
    bus = xSemaphoreCreateMutex()
    stopping = Shared("stopping", False)
    sleeper: list[Any] = [None]

    def odom(_: Any) -> None:
        while True:
            vTaskDelay(1)
            cpu_us(800)
            xSemaphoreTake(bus, portMAX_DELAY)
            if stopping.get():
                xSemaphoreGive(bus)
                xTaskNotifyGive(sleeper[0])
                vTaskDelete(None)
            cpu_us(50)
            xSemaphoreGive(bus)

    def sleep(_: Any) -> None:
        sleeper[0] = xTaskGetCurrentTaskHandle()
        vTaskDelay(2)
        xSemaphoreTake(bus, portMAX_DELAY)
        stopping.set(True)
        xSemaphoreGive(bus)
        ulTaskNotifyTake(pdTRUE, portMAX_DELAY)  # odom has let go of the bus for good
        vSemaphoreDelete(bus)
        vTaskDelete(None)

    spawn(odom, "odom", 3, 1)
    spawn(sleep, "sleep", 2, 0)
