"""A small built-in kernel demo: periodic tasks on both cores sharing a mutex (the main job
until the full robot assembly takes over)."""

from __future__ import annotations

from typing import Any

from emu.arduino import Serial, millis
from emu.freertos import (
    cpu_us,
    pdFALSE,
    pdMS_TO_TICKS,
    portMAX_DELAY,
    vTaskDelete,
    xPortGetCoreID,
    xSemaphoreCreateMutex,
    xSemaphoreGive,
    xSemaphoreTake,
    xTaskCreatePinnedToCore,
    xTaskDelayUntil,
    xTaskGetTickCount,
)

#: (name, core, priority, period ms, work µs, lock hold µs)
DEMO_TASKS = (
    ("odom", 1, 3, 5, 300, 200),
    ("lidar", 1, 2, 33, 2000, 12000),
    ("motion", 1, 3, 20, 400, 1500),
    ("cam", 0, 1, 200, 60000, 0),
)


def demo_app_main(stats: dict[str, Any] | None = None) -> None:
    """Start the demo tasks; ``stats`` collects activations and overruns per task."""
    stats = {} if stats is None else stats
    bus = xSemaphoreCreateMutex()

    def periodic(spec: tuple) -> Any:
        name, _core, _prio, period, work, hold = spec

        def body(_: Any) -> None:
            s = stats.setdefault(name, {"runs": 0, "overruns": 0})
            Serial.printf("[%6d] %s started on core %d\n", millis(), name, xPortGetCoreID())
            last = [xTaskGetTickCount()]
            while True:
                s["runs"] += 1
                if hold:
                    xSemaphoreTake(bus, portMAX_DELAY)
                    cpu_us(hold)
                    xSemaphoreGive(bus)
                cpu_us(work)
                if xTaskDelayUntil(last, pdMS_TO_TICKS(period)) == pdFALSE:
                    s["overruns"] += 1
        return body

    for spec in DEMO_TASKS:
        name, core, prio, *_ = spec
        xTaskCreatePinnedToCore(periodic(spec), name, 4096, None, prio, None, core)
    vTaskDelete(None)
