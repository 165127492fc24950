"""LEDC timers and outputs, the RMT wire time, the WS2812's bit decoding and latch, a GPIO LED."""

from __future__ import annotations

import pytest

from devices.led import GpioLed
from devices.ws2812 import RESET_NS, WS2812
from emu.ledc import LEDC, timer_divider
from emu.rmt import RMT
from tests.devices.helpers import FakeKernel

ONE, ZERO = (1, 8, 0, 4), (1, 4, 0, 8)  # 100 ns ticks


def bits(*octets: int) -> list[tuple[int, int, int, int]]:
    return [ONE if o & (0x80 >> i) else ZERO for o in octets for i in range(8)]


@pytest.mark.parametrize("hz, bits_, clock", [
    (2000, 10, "APB_CLK"), (50, 10, "XTAL_CLK"), (20, 10, "RC_FAST_CLK"), (78125, 10, "APB_CLK"),
])
def test_timer_picks_a_clock_that_reaches_the_frequency(hz: int, bits_: int, clock: str) -> None:
    found = timer_divider(hz, bits_)
    assert found is not None and found[0] == clock


@pytest.mark.parametrize("hz, bits_", [(0, 10), (10, 10), (100_000, 10), (1000, 0), (1000, 15)])
def test_unreachable_frequencies_are_rejected(hz: int, bits_: int) -> None:
    assert timer_divider(hz, bits_) is None
    dev = LEDC()
    assert not dev.config_timer(0, hz, bits_)
    assert dev.timers[0].div == 0  # left unconfigured


def test_channel_output_pulse_width_and_history() -> None:
    k = FakeKernel()
    dev = LEDC()
    dev.attach(k)
    assert dev.config_timer(0, 50, 10)
    dev.config_channel(0, 9, 0, 0)
    k.now_ns = 5
    dev.set_duty(0, 76)
    hz, duty, high = dev.output(9)
    assert hz == pytest.approx(50.0, rel=1e-6) and duty == 76
    assert high == pytest.approx(76 * 20000 / 1024, rel=1e-6)  # 1484.4 us
    assert dev.history[9][-1][0] == 5
    assert ("signal", {"name": "ledc.gpio9.high_us", "value": high}) in k.events
    dev.config_channel(0, None, 0)
    assert dev.output(9) == (0.0, 0, 0.0)  # released: the pin is silent


def test_a_frequency_change_moves_every_channel_on_the_timer() -> None:
    dev = LEDC()
    assert dev.config_timer(1, 2000, 10)
    dev.config_channel(2, 7, 1, 511)
    assert dev.output(7)[0] == pytest.approx(2000, rel=1e-3)
    assert dev.config_timer(1, 440, 10)
    assert dev.output(7)[0] == pytest.approx(440, rel=1e-3)
    assert dev.duty_fraction(7) == pytest.approx(511 / 1024)


def test_rmt_wire_time_and_delivery() -> None:
    rmt = RMT()
    got: list[tuple] = []
    rmt.wire(4, lambda s, t, tick: got.append((len(s), t, tick)))
    assert rmt.init_channel(4, 10_000_000)
    sym = bits(0xFF, 0, 0x0F)
    assert rmt.wire_time_ns(4, sym) == 24 * 1200
    rmt.transmitted(4, sym, 1000)
    assert got == [(24, 1000, 100)]
    with pytest.raises(ValueError, match="15-bit"):
        rmt.wire_time_ns(4, [(1, 0x8000, 0, 1)])


def test_ws2812_decodes_grb_and_shows_after_the_reset() -> None:
    k = FakeKernel()
    px = WS2812()
    px.attach(k)
    px.receive(bits(0x10, 0x20, 0x30), 0, 100)  # G, R, B
    end = 24 * 1200
    assert px.rgb == (0, 0, 0)  # not latched yet
    k.now_ns = end + RESET_NS
    assert px.rgb == (0x20, 0x10, 0x30)
    assert px.history == [(end + RESET_NS, (0x20, 0x10, 0x30))]


def test_ws2812_part_order_and_pass_through_without_a_reset() -> None:
    k = FakeKernel()
    px = WS2812(order="RGB")
    px.attach(k)
    px.receive(bits(255, 0, 0), 0, 100)
    end = 24 * 1200
    px.receive(bits(0, 255, 0), end + 10_000, 100)  # only 10 us low: no reset in between
    k.now_ns = 10**9
    assert px.rgb == (255, 0, 0)  # the second frame went on to DOUT
    assert px.passed_bits == 24
    px.receive(bits(0, 255, 0), 10**9, 100)
    k.now_ns = 2 * 10**9
    assert px.rgb == (0, 255, 0)


def test_ws2812_rejects_symbols_outside_the_tolerance() -> None:
    px = WS2812()
    px.receive([(1, 6, 0, 6)] + bits(1, 2, 3)[1:], 0, 100)  # 0.6/0.6 us: neither 0 nor 1
    px.kernel = type("K", (), {"now_ns": 10**9})()
    assert px.bad_symbols == 1 and px.rgb == (0, 0, 0)
    with pytest.raises(ValueError, match="permutation"):
        WS2812(order="RGX")


class _Pins:
    def __init__(self) -> None:
        self.fns: list = []

    def add_listener(self, pin: int, fn) -> None:  # noqa: ANN001
        self.fns.append(fn)


def test_gpio_led_active_low() -> None:
    k = FakeKernel()
    k.pins = _Pins()  # type: ignore[attr-defined]
    led = GpioLed(21, active_low=True)
    led.attach(k)
    k.pins.fns[0](21, 0, 7)  # type: ignore[attr-defined]
    assert led.lit and led.history == [(7, True)]
    k.pins.fns[0](21, 1, 9)  # type: ignore[attr-defined]
    assert not led.lit
