"""Lost update across cores: two tasks count packets with an unprotected read-modify-write.

``rx`` (core 0) counts every 2 ms at the tick, ``tx`` (core 1) every 3 ms, 200 µs after the tick.
Nominally their updates never overlap; a task held between its load and its store loses the
other's increment. The twin wraps the update in a portMUX critical section.
"""

from __future__ import annotations

from typing import Any

from emu.freertos import cpu_us, portENTER_CRITICAL, portEXIT_CRITICAL, portMUX_TYPE, vTaskDelay
from emu.kernel import Kernel
from emu.shared import Shared
from tests.races.zoo._util import out, result, spawn

ROUNDS = 4
UNTIL_MS = 16.0


def _program(locked: bool) -> None:
    packets = Shared("packets", 0)
    mux = portMUX_TYPE("stats_mux")

    def count() -> None:
        if locked:
            portENTER_CRITICAL(mux)
        v = packets.get()
        cpu_us(20)  # format the stats line
        packets.set(v + 1)
        if locked:
            portEXIT_CRITICAL(mux)

    def rx(_: Any) -> None:
        for _i in range(ROUNDS):
            vTaskDelay(2)
            count()
        out()["rx"] = True
        while True:
            vTaskDelay(1000)

    def tx(_: Any) -> None:
        for _i in range(ROUNDS):
            vTaskDelay(3)
            cpu_us(200)
            count()
        out()["tx"] = True
        while True:
            vTaskDelay(1000)

    out()["packets"] = packets
    spawn(rx, "rx", 3, 0)
    spawn(tx, "tx", 3, 1)


def buggy() -> None:
    _program(locked=False)


def fixed() -> None:
    _program(locked=True)


def check(k: Kernel) -> None:
    r = result(k)
    assert r.get("rx") and r.get("tx"), "the counters did not finish"
    n = r["packets"].peek()
    assert n == 2 * ROUNDS, f"packets = {n}, expected {2 * ROUNDS}: an increment was lost"
