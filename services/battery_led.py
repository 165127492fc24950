"""The USB battery pulse on the RGB LED (main.cpp:450-501), run from loop() step 4.

While USB power is present, no WebSocket client is connected, no MIDI LED control came in the
last 20 s and the last client left at least 3 s ago, the loop owns the LED: WebSocket LED
commands are gated off and, at most every 20 ms, the LED shows the battery colour (red at or
below 3.30 V, yellow at 3.70 V, green at or above 4.20 V, linear in between) "breathing" with a
2.5 s cosine between 35 % and 100 % brightness. While the chime holds the LED lock the step is
skipped entirely (the gate stays as it was); otherwise, when the loop does not own the LED, the
gate is opened. Each pulse write is an ActuatorService LED use, so it keeps the rail wanted.

Where the spec is silent (emulation choices): the times "last MIDI LED" and "last disconnect"
start at 0 and are compared as unsigned differences, so the pulse waits 20 s after boot; the
cosine starts at its dimmest at millis() = 0; channels are truncated to integers.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from services.config.c_numbers import f32
from services.config.robot_config import LOOP_TIMINGS
from services.util.c_float import to_uint8

MIDI_LED_QUIET_MS = 20_000
BRIGHT_MIN, BRIGHT_MAX = 0.35, 1.0
COLOUR_STOPS: tuple[tuple[float, tuple[int, int, int]], ...] = (
    (3.30, (255, 0, 0)), (3.70, (255, 255, 0)), (4.20, (0, 255, 0)))
"""Battery volts -> colour, interpolated linearly between the stops."""


def battery_colour(volts: float) -> tuple[float, float, float]:
    """The battery colour for ``volts`` (clamped to the end stops)."""
    lo_v, lo_c = COLOUR_STOPS[0]
    if volts <= lo_v:
        return tuple(float(c) for c in lo_c)  # type: ignore[return-value]
    for hi_v, hi_c in COLOUR_STOPS[1:]:
        if volts <= hi_v:
            t = (volts - lo_v) / (hi_v - lo_v)
            return tuple(a + (b - a) * t for a, b in zip(lo_c, hi_c, strict=True))  # type: ignore[return-value]
        lo_v, lo_c = hi_v, hi_c
    return tuple(float(c) for c in lo_c)  # type: ignore[return-value]


def breathing(now_ms: int) -> float:
    """Brightness 0.35..1.0 on a 2.5 s cosine."""
    phase = (now_ms % LOOP_TIMINGS.breathing_period_ms) / LOOP_TIMINGS.breathing_period_ms
    return f32(BRIGHT_MIN + (BRIGHT_MAX - BRIGHT_MIN) * 0.5 * (1.0 - math.cos(2 * math.pi * phase)))


class BatteryLed:
    """The loop's battery-pulse state: when it last wrote the LED."""

    def __init__(self) -> None:
        self.last_update_ms = 0
        self.owns = False

    def update(self, now_ms: int, act: Any, usb_present: bool, ws_clients: int,
               last_disconnect_ms: int, last_midi_led_ms: int,
               volts: Callable[[], float]) -> None:
        """One loop pass of the pulse logic (``act``: the ActuatorService; ``volts`` reads the
        battery ADC, only when the pulse writes)."""
        if act.is_led_locked(now_ms):
            return
        owns = (usb_present and ws_clients == 0
                and (now_ms - last_midi_led_ms) & 0xFFFFFFFF >= MIDI_LED_QUIET_MS
                and (now_ms - last_disconnect_ms) & 0xFFFFFFFF >= LOOP_TIMINGS.ws_grace_ms)
        self.owns = owns
        act.set_ws_led_enabled(not owns)
        if not owns or now_ms - self.last_update_ms < LOOP_TIMINGS.battery_led_update_ms:
            return
        self.last_update_ms = now_ms
        k = breathing(now_ms)
        r, g, b = (to_uint8(f32(c * k)) for c in battery_colour(volts()))
        act.set_led(r, g, b)


__all__ = ["BatteryLed", "battery_colour", "breathing"]
