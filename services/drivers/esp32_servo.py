"""ESP32Servo's Servo on arduino-esp32's LEDC: 50 Hz frames, a 10-bit timer, pulse in ticks.

`attach(pin, min_us, max_us)` puts the pin on LEDC at 50 Hz with the library's default 10-bit
timer width. `write(v)`: a value below 500 is an angle, clamped to 0..180 and mapped with
Arduino's integer `map` onto [min_us, max_us]; anything else is already microseconds.
`writeMicroseconds(us)` clamps to [min_us, max_us] and converts to timer ticks, truncated
(us / (20000 / 1024)), so 1500 us comes out as 76 ticks = 1484.4 us on the wire.
"""

from __future__ import annotations

from emu.esp32_hal_ledc import ledcAttach, ledcDetach, ledcWrite
from services.config.c_numbers import f32
from services.util.c_float import to_int32

REFRESH_CPS = 50
REFRESH_USEC = 20_000
DEFAULT_TIMER_WIDTH = 10
MIN_PULSE_WIDTH = 500
MAX_PULSE_WIDTH = 2500


def arduino_map(x: int, in_min: int, in_max: int, out_min: int, out_max: int) -> int:
    """Arduino's `map` in long arithmetic (division truncates toward zero)."""
    num = (x - in_min) * (out_max - out_min)
    den = in_max - in_min
    q = abs(num) // abs(den)
    return (q if (num >= 0) == (den > 0) else -q) + out_min


class Servo:
    """One hobby servo on an LEDC channel."""

    def __init__(self) -> None:
        self.pin: int | None = None
        self.min_us = MIN_PULSE_WIDTH
        self.max_us = MAX_PULSE_WIDTH
        self.ticks = 0
        self.timer_width = DEFAULT_TIMER_WIDTH

    def attach(self, pin: int, min_us: int = MIN_PULSE_WIDTH, max_us: int = MAX_PULSE_WIDTH) -> int:
        """Attach ``pin`` at 50 Hz; the LEDC channel's 1-based number, 0 if none was free."""
        if not ledcAttach(pin, REFRESH_CPS, self.timer_width):
            return 0
        self.pin = pin
        self.min_us = max(MIN_PULSE_WIDTH, int(min_us))
        self.max_us = min(MAX_PULSE_WIDTH, int(max_us))
        return 1

    def attached(self) -> bool:
        """Whether the servo has a pin."""
        return self.pin is not None

    def detach(self) -> None:
        """Stop the pulses and release the channel."""
        if self.pin is not None:
            ledcDetach(self.pin)
            self.pin = None

    def write(self, value: int) -> None:
        """An angle (below 500) or a pulse width in us."""
        value = int(value)
        if value < MIN_PULSE_WIDTH:
            value = max(0, min(180, value))
            value = arduino_map(value, 0, 180, self.min_us, self.max_us)
        self.writeMicroseconds(value)

    def writeMicroseconds(self, us: int) -> None:  # noqa: N802
        """Clamp to the attach range, convert to ticks and write the duty."""
        if self.pin is None:
            return
        us = max(self.min_us, min(self.max_us, int(us)))
        tick_us = f32(f32(REFRESH_USEC) / f32(1 << self.timer_width))
        self.ticks = to_int32(f32(f32(us) / tick_us))
        ledcWrite(self.pin, self.ticks)

    def readMicroseconds(self) -> int:  # noqa: N802
        """The pulse width written, back from ticks."""
        return int(self.ticks * REFRESH_USEC / (1 << self.timer_width))


__all__ = ["DEFAULT_TIMER_WIDTH", "MAX_PULSE_WIDTH", "MIN_PULSE_WIDTH", "REFRESH_CPS", "Servo",
           "arduino_map"]
