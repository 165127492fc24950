"""Torn read of a multi-field struct: the pose is stored and loaded field by field.

``odom`` (core 1) publishes ``{x, y, yaw}`` every 2 ms at the tick (all three fields equal to
the sample number); ``net_tx`` (core 0) copies it every 3 ms, 300 µs after the tick. A writer
or reader held between two fields mixes two samples. The twin guards both with the PoseBus mux.
"""

from __future__ import annotations

from typing import Any

from emu.freertos import cpu_us, portENTER_CRITICAL, portEXIT_CRITICAL, portMUX_TYPE, vTaskDelay
from emu.kernel import Kernel
from emu.shared import SharedStruct
from tests.races.zoo._util import out, result, spawn

UNTIL_MS = 14.0


def _program(locked: bool) -> None:
    pose = SharedStruct("pose", x_mm=0.0, y_mm=0.0, yaw=0.0)
    mux = portMUX_TYPE("pose_mux")
    torn: list[dict[str, float]] = []
    out()["torn"] = torn

    def odom(_: Any) -> None:
        n = 0
        while True:
            vTaskDelay(2)
            n += 1
            if locked:
                portENTER_CRITICAL(mux)
            pose.update(x_mm=float(n), y_mm=float(n), yaw=float(n))
            if locked:
                portEXIT_CRITICAL(mux)

    def net_tx(_: Any) -> None:
        while True:
            vTaskDelay(3)
            cpu_us(300)
            if locked:
                portENTER_CRITICAL(mux)
            p = pose.snapshot()
            if locked:
                portEXIT_CRITICAL(mux)
            if len(set(p.values())) > 1:
                torn.append(p)

    spawn(odom, "odom", 3, 1)
    spawn(net_tx, "net_tx", 2, 0)


def buggy() -> None:
    _program(locked=False)


def fixed() -> None:
    _program(locked=True)


def check(k: Kernel) -> None:
    torn = result(k)["torn"]
    assert not torn, f"net_tx read a torn pose {torn[0]}"
