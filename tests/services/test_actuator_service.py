"""ActuatorService and its drivers, at the peripherals: servo pulse widths, the buzzer's LEDC
frequency and duty, the WS2812's bit stream and colour, auto power, the WS LED gate."""

from __future__ import annotations

from typing import Any

import pytest

from emu.arduino import delayMicroseconds, millis
from emu.kernel import current_kernel
from services.actuator_service import ActuatorService
from services.board_power_lib import BoardPowerLib
from services.drivers.adafruit_neopixel import LATCH_US
from services.drivers.esp32_servo import arduino_map
from services.net.ws_text import parse_text_command
from tests.services.actuator_hw import run_with_actuators

TICK_US = 20000 / 1024  # ESP32Servo: 50 Hz frames, 10-bit timer


def pulse(deg: int) -> float:
    """The wire pulse width for a whole-degree angle."""
    return int(arduino_map(deg, 0, 180, 500, 2500) / TICK_US) * TICK_US


def started(power: bool = True) -> ActuatorService:
    a = ActuatorService()
    p = BoardPowerLib()
    if power:
        p.begin()
    a.configure_auto_power(True, 1200, 12, p)
    a.begin()
    a.set_ws_led_enabled(True)
    return a


def test_begin_centres_the_servos_silences_the_buzzer_and_clears_the_led() -> None:
    a, k, ledc, px = run_with_actuators(started)
    assert ledc.high_us(9) == pytest.approx(pulse(90)) == pytest.approx(1484.375)
    assert ledc.high_us(8) == pytest.approx(pulse(90))
    assert ledc.output(9)[0] == pytest.approx(50.0, rel=1e-6)
    assert ledc.output(7)[1] == 0 and ledc.output(7)[0] == pytest.approx(2000, rel=1e-3)
    assert px.frames >= 1 and px.rgb == (0, 0, 0)
    assert a.state()["servo1_deg"] == 90


@pytest.mark.parametrize("text, pin, deg", [
    ('{"servo1":180}', 9, 180), ('{"servo2":"45"}', 8, 45), ('{"servo1":200.7}', 9, 180),
    ('{"servo1": -3}', 9, 0), ('{"servo2":33.9}', 8, 33), ('{"servo1":nan}', 9, 180),
])
def test_servo_text_commands_set_the_pulse_width(text: str, pin: int, deg: int) -> None:
    def go() -> Any:
        a = started()
        cmd = parse_text_command(text)
        return a.apply_ws_settings(cmd)
    handled, _k, ledc, _px = run_with_actuators(go)
    assert handled
    assert ledc.high_us(pin) == pytest.approx(pulse(deg))


def test_buzzer_text_commands_set_the_ledc_frequency_and_duty() -> None:
    seen: list[tuple[float, int]] = []

    def go() -> None:
        a = started()
        ledc = current_kernel().hw["ledc"]
        for text in ('{"buzzer":2000}', '{"buzzer":440.9}', '{"buzzer":0}', '{"buzzer":5}',
                     '{"buzzer":"3000"}', '{"buzzer":-1}'):
            a.handle_ws_text(text)
            hz, duty, _ = ledc.output(7)
            seen.append((round(hz), duty))
    run_with_actuators(go)
    assert seen == [(2000, 511), (440, 511), (440, 0), (440, 0), (3000, 511), (3000, 0)]
    # 5 Hz is below what a 10-bit LEDC timer divides down to: rejected, so the buzzer is off


def test_led_text_command_reaches_the_ws2812_as_a_bit_stream() -> None:
    frames: list[tuple] = []

    def go() -> None:
        a = started()
        rmt = current_kernel().hw["rmt"]
        px = current_kernel().hw["ws2812"]
        rmt.wire(4, lambda s, t, tick: (frames.append(s), px.receive(s, t, tick)))
        a.handle_ws_text('{"led":{"r":300,"g":16,"b":-5}}')
        delayMicroseconds(100)
    _r, _k, _ledc, px = run_with_actuators(go)
    want = [int(b) for b in f"{255:08b}{16:08b}{0:08b}"]  # the board's part takes R, G, B
    assert [1 if s == (1, 8, 0, 4) else 0 for s in frames[-1]] == want
    assert px.rgb == (255, 16, 0)


def test_led_text_is_dropped_while_the_gate_is_closed_but_servos_still_act() -> None:
    def go() -> Any:
        a = started()
        a.set_ws_led_enabled(False)
        return a.handle_ws_text('{"r":1,"g":2,"b":3,"servo2":10}'), a.led_rgb()
    (handled, rgb), _k, ledc, px = run_with_actuators(go)
    assert handled and rgb == (0, 0, 0) and px.rgb == (0, 0, 0)
    assert ledc.high_us(8) == pytest.approx(pulse(10))


def test_led_needs_all_three_keys() -> None:
    def go() -> Any:
        a = started()
        return a.handle_ws_text('{"led":{"r":9,"g":9}}'), a.led_rgb()
    (handled, rgb), *_ = run_with_actuators(go)
    assert not handled and rgb == (0, 0, 0)


def test_auto_power_turns_the_rail_on_and_settles_in_the_caller() -> None:
    def go() -> Any:
        a = started()
        a.power.set_system_enabled(False)
        t0 = millis()
        a.set_led(1, 1, 1)  # the LED does no power check
        t1 = millis()
        on_after_led = a.power.system_enabled()
        a.set_servo1_deg(10)
        return t1 - t0, on_after_led, millis() - t1, a.power.system_enabled()
    (led_ms, led_on, servo_ms, on), *_ = run_with_actuators(go)
    assert led_ms == 0 and not led_on
    assert servo_ms == 12 and on


def test_wants_power_while_sounding_or_recently_used() -> None:
    def go() -> Any:
        a = started()
        now = millis()
        out = [a.wants_peripheral_power(now + 1199), a.wants_peripheral_power(now + 1200)]
        a.set_buzzer_tone(1000)
        out.append(a.wants_peripheral_power(now + 10_000))
        a.buzzer_off()
        out.append(a.wants_peripheral_power(millis() + 10_000))
        return out
    out, *_ = run_with_actuators(go)
    assert out == [True, False, True, False]


def test_led_lock_is_absolute_time() -> None:
    def go() -> Any:
        a = started()
        a.lock_led(500)
        now = millis()
        return a.is_led_locked(now + 499), a.is_led_locked(now + 500)
    out, *_ = run_with_actuators(go)
    assert out == (True, False)


def test_show_waits_out_the_latch_and_the_wire() -> None:
    def go() -> Any:
        a = started()
        k = current_kernel()
        delayMicroseconds(1000)
        t0 = k.now_ns
        a.set_led(1, 2, 3)
        t1 = k.now_ns
        a.set_led(3, 2, 1)  # straight after: the library waits until 300 us after the last end
        return t1 - t0, k.now_ns - t1
    (first, second), *_ = run_with_actuators(go)
    assert 24 * 1200 <= first < 24 * 1200 + 80_000  # wire time + the RMT and LEDC set-up
    assert second >= LATCH_US * 1000 + 24 * 1200


def test_all_off_detaches_the_servos() -> None:
    def go() -> None:
        a = started()
        a.set_buzzer_tone(800)
        a.set_led(9, 9, 9)
        a.all_off()
        a.set_servo1_deg(40)  # a detached servo ignores it
        delayMicroseconds(100)  # past the WS2812's reset latch
    _r, _k, ledc, px = run_with_actuators(go)
    assert ledc.output(9) == (0.0, 0, 0.0) and ledc.output(8) == (0.0, 0, 0.0)
    assert ledc.output(7)[1] == 0 and px.rgb == (0, 0, 0)
