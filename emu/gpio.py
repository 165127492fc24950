"""The pin table behind pinMode/digitalWrite/digitalRead/analogRead: what devices drive and see."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

INPUT, OUTPUT, INPUT_PULLUP, INPUT_PULLDOWN, OUTPUT_OPEN_DRAIN = 0x01, 0x03, 0x05, 0x09, 0x13
LOW, HIGH = 0, 1
RISING, FALLING, CHANGE = 0x01, 0x02, 0x03


class PinTable:
    """Per-pin mode, written level, external drivers and listeners.

    A pin reads as: the driving device's level if one drives it (open-drain lines are wired-AND
    with the MCU's own output), else the MCU's written level if it is an output, else the pull.
    """

    def __init__(self, kernel: Any) -> None:
        self.k = kernel
        self.modes: dict[int, int] = {}
        self.levels: dict[int, int] = {}
        self.drivers: dict[int, Callable[[], int | None]] = {}
        self.analog: dict[int, Callable[[], int]] = {}
        self.listeners: dict[int, list[Callable[[int, int, int], None]]] = {}
        self.irqs: dict[int, tuple[Callable, int, int]] = {}
        self.history: dict[int, list[tuple[int, int]]] = {}

    def pin_mode(self, pin: int, mode: int) -> None:
        self.modes[pin] = mode

    def write(self, pin: int, level: int) -> None:
        level = 1 if level else 0
        old = self.read(pin)
        self.levels[pin] = level
        self.history.setdefault(pin, []).append((self.k.now_ns, level))
        for fn in self.listeners.get(pin, ()):
            fn(pin, level, self.k.now_ns)
        self._edge(pin, old)

    def read(self, pin: int) -> int:
        mode = self.modes.get(pin, INPUT)
        drv = self.drivers.get(pin)
        ext = drv() if drv is not None else None
        if mode == OUTPUT:
            return self.levels.get(pin, 0)
        if mode == OUTPUT_OPEN_DRAIN:
            return 0 if ext == 0 else self.levels.get(pin, 0)
        if ext is not None:
            return 1 if ext else 0
        return 1 if mode == INPUT_PULLUP else 0 if mode == INPUT_PULLDOWN else \
            self.levels.get(pin, 0)

    def add_listener(self, pin: int, fn: Callable[[int, int, int], None]) -> None:
        self.listeners.setdefault(pin, []).append(fn)

    def set_driver(self, pin: int, fn: Callable[[], int | None] | None) -> None:
        if fn is None:
            self.drivers.pop(pin, None)
        else:
            self.drivers[pin] = fn

    def set_analog(self, pin: int, fn: Callable[[], int]) -> None:
        self.analog[pin] = fn

    def analog_read(self, pin: int) -> int:
        fn = self.analog.get(pin)
        return int(fn()) if fn is not None else 0

    def attach_interrupt(self, pin: int, handler: Callable, mode: int, core: int) -> None:
        self.irqs[pin] = (handler, mode, core)

    def detach_interrupt(self, pin: int) -> None:
        self.irqs.pop(pin, None)

    def driver_changed(self, pin: int, old: int) -> None:
        """A device changed what it drives on ``pin``: fire an attached interrupt on an edge."""
        self._edge(pin, old)

    def _edge(self, pin: int, old: int) -> None:
        irq = self.irqs.get(pin)
        if irq is None:
            return
        new = self.read(pin)
        if new == old:
            return
        handler, mode, core = irq
        if mode == CHANGE or (mode == RISING and new) or (mode == FALLING and not new):
            self.k.raise_interrupt(core, handler, name=f"gpio{pin}")
