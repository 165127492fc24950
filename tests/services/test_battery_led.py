"""The USB battery pulse: the colour ramp, the breathing, who owns the LED and the WS LED gate."""

from __future__ import annotations

from typing import Any

import pytest

from emu.arduino import delay, millis
from services.actuator_service import ActuatorService
from services.battery_led import BatteryLed, battery_colour, breathing
from tests.services.actuator_hw import run_with_actuators


def test_colour_ramp_and_breathing() -> None:
    assert battery_colour(3.0) == (255.0, 0.0, 0.0)
    assert battery_colour(3.5) == pytest.approx((255.0, 127.5, 0.0))
    assert battery_colour(3.7) == (255.0, 255.0, 0.0)
    assert battery_colour(3.95) == pytest.approx((127.5, 255.0, 0.0))
    assert battery_colour(4.5) == (0.0, 255.0, 0.0)
    assert breathing(0) == pytest.approx(0.35) and breathing(1250) == pytest.approx(1.0)
    assert breathing(2500) == pytest.approx(0.35)


def test_the_pulse_owns_the_led_only_when_usb_and_quiet() -> None:
    def go() -> Any:
        a = ActuatorService()
        a.begin()
        led = BatteryLed()
        out = []
        delay(20_000 - millis())  # the MIDI quiet time counts from 0 at boot

        def step(usb: bool, clients: int, disc: int = 0, midi: int = 0) -> None:
            led.update(millis(), a, usb, clients, disc, midi, lambda: 3.7)
            out.append((led.owns, a.ws_led_enabled(), a.led_rgb()))
            delay(25)
        step(True, 0)  # owns: gate closed, yellow at the breathing brightness
        step(True, 1)  # a client: the gate opens, the LED is left alone
        step(True, 0, disc=millis() - 1000)  # 1 s after the last client left: not yet
        step(True, 0, midi=millis() - 5000)  # MIDI LED control 5 s ago
        step(False, 0)  # no USB
        a.lock_led(500)
        a.set_ws_led_enabled(False)
        step(False, 0)  # locked by a chime: skipped entirely, the gate stays as it was
        return out
    out, *_ = run_with_actuators(go)
    k = breathing(20_000)
    assert out[0][:2] == (True, False)
    assert out[0][2] == (int(255 * k), int(255 * k), 0)
    assert [o[:2] for o in out[1:5]] == [(False, True)] * 4
    assert all(o[2] == out[0][2] for o in out[1:5])
    assert out[5][1] is False
