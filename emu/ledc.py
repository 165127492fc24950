"""ESP32-S3 LEDC (LED PWM controller), peripheral level: 4 timers, 8 low-speed channels.

Each timer divides a source clock (APB 80 MHz, XTAL 40 MHz or RC_FAST ~17.5 MHz; ESP32-S3 TRM
ch. 36) by an 18-bit divider with 8 fractional bits (1.0 <= div < 1024) and counts to
2^resolution; a channel compares its duty against its timer's counter and drives its GPIO. A
(frequency, resolution) no clock source can reach is rejected, as ESP-IDF's ledc_timer_config
rejects it (the firmware's buzzer then goes silent, BuzzerLib.h). The output of every pin is
observable as (frequency, duty, high time) and published as ``signal`` events for the trace
(`<name>.gpioN.hz`, `.duty`, `.high_us`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

N_TIMERS = 4
N_CHANNELS = 8
MAX_RESOLUTION_BITS = 14  # LEDC_TIMER_14_BIT is the S3's widest
DIV_FRAC_BITS = 8
DIV_MIN = 1 << DIV_FRAC_BITS  # 1.0
DIV_MAX = 1 << 18  # exclusive: 1024.0
CLOCK_SOURCES: tuple[tuple[str, int], ...] = (
    ("APB_CLK", 80_000_000), ("XTAL_CLK", 40_000_000), ("RC_FAST_CLK", 17_500_000))
"""Source clocks in the order LEDC_AUTO_CLK tries them (emulation choice: the fastest first)."""


@dataclass
class LedcTimer:
    """One timer: source clock, divider (8.8 fixed point) and duty resolution."""

    freq_hz: int = 0
    resolution: int = 0
    clock: str = ""
    div: int = 0  # divider in 1/256 units; 0 = unconfigured

    @property
    def actual_hz(self) -> float:
        """The frequency the counter really runs at."""
        if not self.div:
            return 0.0
        clk = dict(CLOCK_SOURCES)[self.clock]
        return clk * DIV_MIN / (self.div * (1 << self.resolution))


@dataclass
class LedcChannel:
    """One channel: its GPIO, its timer and its duty (counter ticks high per period)."""

    pin: int | None = None
    timer: int = 0
    duty: int = 0


def timer_divider(freq_hz: int, resolution: int) -> tuple[str, int] | None:
    """(clock, divider) reaching ``freq_hz`` at ``resolution`` bits, or None (rejected)."""
    if freq_hz <= 0 or not 1 <= resolution <= MAX_RESOLUTION_BITS:
        return None
    counts = freq_hz * (1 << resolution)
    for name, clk in CLOCK_SOURCES:
        div = (clk * DIV_MIN + counts // 2) // counts  # rounded to the nearest 1/256
        if DIV_MIN <= div < DIV_MAX:
            return name, div
    return None


class LEDC:
    """The LEDC peripheral: timer and channel registers and the PWM output of each pin."""

    def __init__(self, name: str = "ledc") -> None:
        self.name = name
        self.kernel: Any = None
        self.timers = [LedcTimer() for _ in range(N_TIMERS)]
        self.channels = [LedcChannel() for _ in range(N_CHANNELS)]
        self.history: dict[int, list[tuple[int, float, int, float]]] = {}
        self._out: dict[int, tuple[float, int, float]] = {}

    def reset(self) -> None:
        """A chip reset: every timer and channel back to power-on (outputs low)."""
        for pin in list(self._out):
            self._publish(pin, 0.0, 0, 0.0)
        self.timers = [LedcTimer() for _ in range(N_TIMERS)]
        self.channels = [LedcChannel() for _ in range(N_CHANNELS)]

    def attach(self, kernel: Any) -> LEDC:
        """Give the peripheral a clock (the kernel's now_ns) and an event sink; returns it."""
        self.kernel = kernel
        return self

    def _now(self) -> int:
        return int(getattr(self.kernel, "now_ns", 0))

    # ---- register writes (what ESP-IDF's ledc driver does) -----------------------------------
    def config_timer(self, timer: int, freq_hz: int, resolution: int) -> bool:
        """ledc_timer_config: program a timer, or reject an unreachable frequency."""
        if not 0 <= timer < N_TIMERS:
            raise ValueError(f"LEDC timer {timer} is not 0..{N_TIMERS - 1}")
        found = timer_divider(int(freq_hz), int(resolution))
        if found is None:
            return False
        clock, div = found
        self.timers[timer] = LedcTimer(int(freq_hz), int(resolution), clock, div)
        self._refresh_timer(timer)
        return True

    def config_channel(self, channel: int, pin: int | None, timer: int, duty: int = 0) -> None:
        """ledc_channel_config: route a channel to a GPIO (None: released) on a timer."""
        if not 0 <= channel < N_CHANNELS:
            raise ValueError(f"LEDC channel {channel} is not 0..{N_CHANNELS - 1}")
        old = self.channels[channel].pin
        self.channels[channel] = LedcChannel(pin, timer, int(duty))
        if old is not None and old != pin:
            self._publish(old, 0.0, 0, 0.0)
        self._refresh(channel)

    def set_duty(self, channel: int, duty: int) -> None:
        """ledc_set_duty + ledc_update_duty: the new duty from the next period."""
        ch = self.channels[channel]
        top = 1 << self.timers[ch.timer].resolution
        ch.duty = max(0, min(int(duty), top))
        self._refresh(channel)

    # ---- outputs --------------------------------------------------------------------------
    def output(self, pin: int) -> tuple[float, int, float]:
        """(frequency Hz, duty ticks, high time us) on ``pin``; (0, 0, 0) when not driven."""
        return self._out.get(pin, (0.0, 0, 0.0))

    def high_us(self, pin: int) -> float:
        """The pulse width on ``pin`` (0 when silent)."""
        return self.output(pin)[2]

    def duty_fraction(self, pin: int) -> float:
        """Duty on ``pin`` as a fraction of the period."""
        for ch in self.channels:
            if ch.pin == pin:
                t = self.timers[ch.timer]
                return ch.duty / (1 << t.resolution) if t.div else 0.0
        return 0.0

    def _refresh_timer(self, timer: int) -> None:
        for i, ch in enumerate(self.channels):
            if ch.timer == timer:
                self._refresh(i)

    def _refresh(self, channel: int) -> None:
        ch = self.channels[channel]
        if ch.pin is None:
            return
        t = self.timers[ch.timer]
        hz = t.actual_hz
        high = ch.duty / (1 << t.resolution) / hz * 1e6 if hz else 0.0
        self._publish(ch.pin, hz, ch.duty, high)

    def _publish(self, pin: int, hz: float, duty: int, high_us: float) -> None:
        new = (hz, duty, high_us)
        if self._out.get(pin) == new:
            return
        self._out[pin] = new
        t = self._now()
        self.history.setdefault(pin, []).append((t, hz, duty, high_us))
        k = self.kernel
        if k is not None and getattr(k, "wants_events", True):
            base = f"{self.name}.gpio{pin}"
            k.event("signal", name=f"{base}.hz", value=hz)
            k.event("signal", name=f"{base}.duty", value=duty)
            k.event("signal", name=f"{base}.high_us", value=high_us)


__all__ = ["CLOCK_SOURCES", "LEDC", "LedcChannel", "LedcTimer", "timer_divider"]
