"""A queue-overwrite loss: the chime's length-1 queue is written with ``xQueueOverwrite``.

``web`` (core 0) queues three cues 100 µs apart; ``chime`` (core 1) plays each for 50 µs and
comes back for the next. Nominally it is always back in time; a chime held before its next
receive finds only the last cue: the middle one was overwritten. The twin uses a queue of 4
with ``xQueueSend``.
"""

from __future__ import annotations

from typing import Any

from emu.freertos import (
    cpu_us,
    portMAX_DELAY,
    vTaskDelay,
    xQueueCreate,
    xQueueOverwrite,
    xQueueReceive,
    xQueueSend,
)
from emu.kernel import Kernel
from tests.races.zoo._util import out, result, spawn

CUES = (1, 2, 3)
UNTIL_MS = 6.0


def _program(overwrite: bool) -> None:
    q = xQueueCreate(1 if overwrite else 4, 2)
    played: list[int] = out().setdefault("played", [])

    def chime(_: Any) -> None:
        buf = [0]
        while True:
            if xQueueReceive(q, buf, portMAX_DELAY):
                played.append(buf[0])
                cpu_us(50)  # play the cue

    def web(_: Any) -> None:
        vTaskDelay(1)
        for cue in CUES:
            if overwrite:
                xQueueOverwrite(q, cue)
            else:
                xQueueSend(q, cue, 0)
            cpu_us(100)
        while True:
            vTaskDelay(1000)

    spawn(chime, "chime", 1, 1)
    spawn(web, "web", 2, 0)


def buggy() -> None:
    _program(overwrite=True)


def fixed() -> None:
    _program(overwrite=False)


def check(k: Kernel) -> None:
    played = result(k).get("played", [])
    assert played == list(CUES), f"chime played {played}, expected {list(CUES)}"
