"""AtomicFlags.hpp: AtomicFlag / AtomicBits, std::atomic wrappers (unused in this build).

Ported on :class:`emu.atomic.Atomic`: every method is one atomic operation with
``std::atomic``'s default order (``seq_cst``), a scheduling point, and the happens-before edges
C++ gives it (so a flag hand-off through them orders the data it publishes). The firmware's
``Flags::`` constants are not listed in the spec; ``Flags`` holds this port's bit names for the
services' handshake flags, for code that wants to use the wrappers.
"""

from __future__ import annotations

from enum import IntFlag

from emu.atomic import Atomic, memory_order_seq_cst

_MASK32 = 0xFFFFFFFF


class AtomicFlag:
    """A std::atomic<bool>: set, clear, test, exchange."""

    __slots__ = ("_a",)

    def __init__(self, value: bool = False, name: str | None = None) -> None:
        self._a = Atomic(name, bool(value))

    def set(self, order: str = memory_order_seq_cst) -> None:
        """store(true)."""
        self._a.store(True, order)

    def clear(self, order: str = memory_order_seq_cst) -> None:
        """store(false)."""
        self._a.store(False, order)

    def test(self, order: str = memory_order_seq_cst) -> bool:
        """load()."""
        return self._a.load(order)

    def exchange(self, value: bool, order: str = memory_order_seq_cst) -> bool:
        """Store ``value``, return the previous value."""
        return self._a.exchange(bool(value), order)

    def test_and_clear(self, order: str = memory_order_seq_cst) -> bool:
        """exchange(false)."""
        return self.exchange(False, order)

    def __bool__(self) -> bool:
        return self.test()


class AtomicBits:
    """A std::atomic<uint32_t> bit set: fetch_or / fetch_and based helpers."""

    __slots__ = ("_a",)

    def __init__(self, value: int = 0, name: str | None = None) -> None:
        self._a = Atomic(name, int(value), bits=32)

    def set(self, bits: int, order: str = memory_order_seq_cst) -> int:
        """fetch_or(bits); returns the previous value."""
        return self._a.fetch_or(bits & _MASK32, order)

    def clear(self, bits: int, order: str = memory_order_seq_cst) -> int:
        """fetch_and(~bits); returns the previous value."""
        return self._a.fetch_and(~bits & _MASK32, order)

    def test(self, bits: int, order: str = memory_order_seq_cst) -> bool:
        """True if any of ``bits`` is set."""
        return bool(self._a.load(order) & bits)

    def test_all(self, bits: int, order: str = memory_order_seq_cst) -> bool:
        """True if all of ``bits`` are set."""
        return self._a.load(order) & bits == bits

    def load(self, order: str = memory_order_seq_cst) -> int:
        """The whole word."""
        return self._a.load(order)

    def store(self, value: int, order: str = memory_order_seq_cst) -> None:
        """Replace the whole word."""
        self._a.store(int(value), order)


class Flags(IntFlag):
    """Bit names for service handshake flags (this port's own; unused by the firmware)."""

    SLEEP_REQUESTED = 1 << 0
    IDLE = 1 << 1
    READY = 1 << 2
    REINIT = 1 << 3
    STOP = 1 << 4
