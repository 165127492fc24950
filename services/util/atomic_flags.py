"""AtomicFlags.hpp: AtomicFlag / AtomicBits, std::atomic wrappers (unused in this build).

A Python operation between two scheduling points is indivisible on the virtual machine, so each
method is atomic as its std::atomic counterpart; none is a scheduling point and none is reported
to the race detectors (a std::atomic access is not a data race). The firmware's `Flags::`
constants are not listed in the spec; `Flags` holds this port's bit names for the services'
handshake flags, for code that wants to use the wrappers.
"""

from __future__ import annotations

from enum import IntFlag


class AtomicFlag:
    """A std::atomic<bool>: set, clear, test, exchange."""

    __slots__ = ("_v",)

    def __init__(self, value: bool = False) -> None:
        self._v = bool(value)

    def set(self) -> None:
        """store(true)."""
        self._v = True

    def clear(self) -> None:
        """store(false)."""
        self._v = False

    def test(self) -> bool:
        """load()."""
        return self._v

    def exchange(self, value: bool) -> bool:
        """Store ``value``, return the previous value."""
        old, self._v = self._v, bool(value)
        return old

    def test_and_clear(self) -> bool:
        """exchange(false)."""
        return self.exchange(False)

    def __bool__(self) -> bool:
        return self._v


class AtomicBits:
    """A std::atomic<uint32_t> bit set: fetch_or / fetch_and based helpers."""

    __slots__ = ("_v",)

    def __init__(self, value: int = 0) -> None:
        self._v = int(value) & 0xFFFFFFFF

    def set(self, bits: int) -> int:
        """fetch_or(bits); returns the previous value."""
        old = self._v
        self._v = (old | bits) & 0xFFFFFFFF
        return old

    def clear(self, bits: int) -> int:
        """fetch_and(~bits); returns the previous value."""
        old = self._v
        self._v = old & ~bits & 0xFFFFFFFF
        return old

    def test(self, bits: int) -> bool:
        """True if any of ``bits`` is set."""
        return bool(self._v & bits)

    def test_all(self, bits: int) -> bool:
        """True if all of ``bits`` are set."""
        return self._v & bits == bits

    def load(self) -> int:
        """The whole word."""
        return self._v

    def store(self, value: int) -> None:
        """Replace the whole word."""
        self._v = int(value) & 0xFFFFFFFF


class Flags(IntFlag):
    """Bit names for service handshake flags (this port's own; unused by the firmware)."""

    SLEEP_REQUESTED = 1 << 0
    IDLE = 1 << 1
    READY = 1 << 2
    REINIT = 1 << 3
    STOP = 1 << 4
