"""A lost task notification: ``motion`` treats each wake-up as one command.

``web`` (core 0) sends a burst of three commands 200 µs apart every 4 ms, notifying ``motion``
(core 1) after each; ``motion`` waits with ``ulTaskNotifyTake(pdTRUE, ...)`` (clear on exit),
handles one command in 100 µs and waits again. Nominally each notification finds it waiting;
a motion task held past two notifications gets a count of 2 and handles 1. The twin handles as
many commands as the count says.
"""

from __future__ import annotations

from typing import Any

from emu.freertos import (
    cpu_us,
    pdTRUE,
    portMAX_DELAY,
    ulTaskNotifyTake,
    vTaskDelay,
    xTaskNotifyGive,
)
from emu.kernel import Kernel
from emu.shared import Shared
from tests.races.zoo._util import out, result, spawn

BURSTS = 2
UNTIL_MS = 12.0


def _program(use_count: bool) -> None:
    handled = Shared("handled", 0)
    out()["handled"] = handled
    motion_h: list[Any] = [None]

    def motion(_: Any) -> None:
        while True:
            n = ulTaskNotifyTake(pdTRUE, portMAX_DELAY)
            handled.set(handled.get() + (n if use_count else 1))
            cpu_us(100)  # apply the command

    def web(_: Any) -> None:
        for _b in range(BURSTS):
            vTaskDelay(4)
            for _i in range(3):
                xTaskNotifyGive(motion_h[0])
                cpu_us(200)
        out()["sent"] = 3 * BURSTS
        while True:
            vTaskDelay(1000)

    motion_h[0] = spawn(motion, "motion", 3, 1)
    spawn(web, "web", 2, 0)


def buggy() -> None:
    _program(use_count=False)


def fixed() -> None:
    _program(use_count=True)


def check(k: Kernel) -> None:
    r = result(k)
    n = r["handled"].peek()
    assert n == r.get("sent"), f"motion handled {n} of {r.get('sent')} commands"
