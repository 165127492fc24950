"""The board's actuator hardware for service tests: LEDC, RMT and the WS2812 on GPIO4."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from devices.ws2812 import WS2812
from emu import Kernel
from emu.freertos import vTaskDelete
from emu.ledc import LEDC
from emu.rmt import RMT
from services.drivers.rgb_led_lib import BOARD_LED_ORDER


def wire_actuators(k: Any) -> tuple[LEDC, RMT, WS2812]:
    """Put the peripherals in ``k.hw`` as the assembly does."""
    ledc, rmt, px = LEDC(), RMT(), WS2812(order=BOARD_LED_ORDER)
    for d in (ledc, rmt, px):
        d.attach(k)
    rmt.wire(4, px.receive)
    k.hw.update({"ledc": ledc, "rmt": rmt, "ws2812": px})
    return ledc, rmt, px


def run_with_actuators(fn: Callable[[], Any], until_ms: float = 60000,
                       ) -> tuple[Any, Kernel, LEDC, WS2812]:
    """fn's result run in app_main on a kernel with the actuator hardware."""
    box: dict[str, Any] = {}

    def app() -> None:
        box["r"] = fn()
        vTaskDelete(None)

    k = Kernel(seed=0)
    ledc, _rmt, px = wire_actuators(k)
    k.run(app, until_ms=until_ms)
    if "r" not in box:
        raise AssertionError("\n".join(str(f) for f in k.findings) or "task did not finish")
    return box["r"], k, ledc, px
