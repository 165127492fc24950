"""LedLib.h: a plain GPIO LED, on/off (optionally active low).

RobotConfig has no pin for it and main.cpp constructs none, so the boot does not use it; the
port is here for completeness of the seed's driver list.
"""

from __future__ import annotations

from emu.arduino import HIGH, LOW, OUTPUT, digitalWrite, pinMode


class LedLib:
    """One LED on ``pin``."""

    def __init__(self, pin: int, active_low: bool = False) -> None:
        self.pin = pin
        self.active_low = active_low
        self.state = False

    def begin(self) -> None:
        """The pin as an output, LED off."""
        pinMode(self.pin, OUTPUT)
        self.set(False)

    def set(self, on: bool) -> None:
        """LED on or off."""
        self.state = bool(on)
        digitalWrite(self.pin, (LOW if on else HIGH) if self.active_low else (HIGH if on else LOW))

    def on(self) -> None:
        """LED on."""
        self.set(True)

    def off(self) -> None:
        """LED off."""
        self.set(False)


__all__ = ["LedLib"]
