"""A deadline overrun under bus contention: the LiDAR polls data-ready while holding the bus.

``odom`` (core 1, every 5 ms with ``xTaskDelayUntil``) reads the IMU over the bus for 200 µs
and integrates for 2 ms. ``lidar`` (core 0) takes the bus 1 ms into each 10 ms frame, polls
the sensor's data-ready once per tick (the sensor is late by 0..8 ticks: a "device" choice,
nominally ready at once) and reads the frame for 1 ms, all with the bus held (hazard H2). A
sensor 6 or more ticks late makes odom's 5 ms sample wait past its period. The twin polls
without the bus and takes it only for the read.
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
    xTaskDelayUntil,
    xTaskGetTickCount,
)
from emu.kernel import current_kernel
from tests.races.zoo._util import spawn

UNTIL_MS = 21.0
MAX_LATE_TICKS = 8


def _program(poll_unlocked: bool) -> None:
    bus = xSemaphoreCreateMutex()

    def odom(_: Any) -> None:
        last = [xTaskGetTickCount()]
        while True:
            xSemaphoreTake(bus, portMAX_DELAY)
            cpu_us(200)
            xSemaphoreGive(bus)
            cpu_us(2000)  # integrate
            xTaskDelayUntil(last, 5)

    def lidar(_: Any) -> None:
        vTaskDelay(1)
        while True:
            late = current_kernel().choose("device", MAX_LATE_TICKS + 1)
            if not poll_unlocked:
                xSemaphoreTake(bus, portMAX_DELAY)
            for _i in range(late):
                vTaskDelay(1)  # data not ready yet
            if poll_unlocked:
                xSemaphoreTake(bus, portMAX_DELAY)
            cpu_us(1000)  # read the 8x8 frame
            xSemaphoreGive(bus)
            vTaskDelay(8)  # the next frame (not a hard period)

    spawn(odom, "odom", 3, 1)
    spawn(lidar, "lidar", 2, 0)


def buggy() -> None:
    _program(poll_unlocked=False)


def fixed() -> None:
    _program(poll_unlocked=True)
