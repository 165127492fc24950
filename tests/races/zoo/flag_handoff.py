"""Flag hand-off without synchronization: a mailbox guarded by a plain ``ready`` flag.

``cam`` (core 0) waits for ``ready == 0``, writes a two-field result and sets ``ready``.
``script`` (core 1) polls 400 µs after each tick; on ``ready`` it clears the flag *first*
and then copies the fields, so a ``cam`` that sees the cleared flag may overwrite the
mailbox mid-copy. The twin hands the mailbox over with two binary semaphores.
"""

from __future__ import annotations

from typing import Any

from emu.freertos import (
    cpu_us,
    vTaskDelay,
    xSemaphoreCreateBinary,
    xSemaphoreGive,
    xSemaphoreTake,
)
from emu.kernel import Kernel
from emu.shared import Shared, SharedStruct
from tests.races.zoo._util import out, result, spawn

UNTIL_MS = 12.0


def buggy() -> None:
    ready = Shared("ready", 0)
    box = SharedStruct("tag_box", id=0, check=0)
    bad = out().setdefault("bad", [])

    def cam(_: Any) -> None:
        n = 0
        while True:
            vTaskDelay(1)
            if ready.get() == 0:
                n += 1
                box.id = n
                cpu_us(30)
                box.check = n
                ready.set(1)

    def script(_: Any) -> None:
        while True:
            vTaskDelay(1)
            cpu_us(400)
            if ready.get():
                ready.set(0)  # BUG: released before the copy
                tag = box.id
                cpu_us(50)
                chk = box.check
                if tag != chk:
                    bad.append((tag, chk))

    spawn(cam, "cam", 1, 0)
    spawn(script, "script", 2, 1)


def fixed() -> None:
    full = xSemaphoreCreateBinary()
    empty = xSemaphoreCreateBinary()
    xSemaphoreGive(empty)
    box = SharedStruct("tag_box", id=0, check=0)
    bad = out().setdefault("bad", [])

    def cam(_: Any) -> None:
        n = 0
        while True:
            vTaskDelay(1)
            if xSemaphoreTake(empty, 0):
                n += 1
                box.id = n
                cpu_us(30)
                box.check = n
                xSemaphoreGive(full)

    def script(_: Any) -> None:
        while True:
            vTaskDelay(1)
            cpu_us(400)
            if xSemaphoreTake(full, 0):
                tag = box.id
                cpu_us(50)
                chk = box.check
                xSemaphoreGive(empty)
                if tag != chk:
                    bad.append((tag, chk))

    spawn(cam, "cam", 1, 0)
    spawn(script, "script", 2, 1)


def check(k: Kernel) -> None:
    bad = result(k).get("bad", [])
    assert not bad, f"script copied a mixed mailbox (id, check) = {bad[0]}"
