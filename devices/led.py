"""A discrete LED on a GPIO (with its series resistor): lit while the pin drives its on level."""

from __future__ import annotations

from typing import Any


class GpioLed:
    """An LED between a GPIO and a rail: ``active_low`` lights it when the pin is low."""

    def __init__(self, pin: int, active_low: bool = False, name: str = "led") -> None:
        self.pin = pin
        self.active_low = active_low
        self.name = name
        self.kernel: Any = None
        self.lit = False
        self.history: list[tuple[int, bool]] = []

    def attach(self, kernel: Any) -> None:
        """Listen to the pin's level on ``kernel.pins``."""
        self.kernel = kernel
        kernel.pins.add_listener(self.pin, self._on_level)

    def _on_level(self, pin: int, level: int, t_ns: int) -> None:
        lit = (level == 0) if self.active_low else (level == 1)
        if lit == self.lit and self.history:
            return
        self.lit = lit
        self.history.append((t_ns, lit))
        k = self.kernel
        if k is not None and getattr(k, "wants_events", True):
            k.event("signal", name=f"{self.name}.gpio{pin}", value=int(lit))


__all__ = ["GpioLed"]
