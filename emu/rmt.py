"""ESP32-S3 RMT (remote control transceiver), TX side: symbol streams clocked out on a GPIO.

A TX channel sends ``rmt_data_t`` symbols (level0, duration0, level1, duration1; durations in
ticks of the channel's resolution, 15 bits each) on its pin; what listens on the pin (a WS2812)
gets the whole stream with its start time and tick length when the transmission ends. The wire
time is the sum of the symbol durations; the caller waits for it (esp32-hal-rmt's rmtWrite).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

N_TX_CHANNELS = 4
MAX_DURATION_TICKS = 0x7FFF
Symbol = tuple[int, int, int, int]
Sink = Callable[[Sequence[Symbol], int, int], None]


@dataclass
class RmtChannel:
    """One TX channel: its pin and tick resolution."""

    pin: int
    resolution_hz: int


class RMT:
    """The RMT peripheral's TX channels and the receivers wired to their pins."""

    def __init__(self, name: str = "rmt") -> None:
        self.name = name
        self.kernel: Any = None
        self.channels: dict[int, RmtChannel] = {}  # pin -> channel
        self.sinks: dict[int, Sink] = {}
        self.frames = 0
        self.busy_ns = 0

    def attach(self, kernel: Any) -> RMT:
        """Give the peripheral the kernel (its clock and event sink); returns it."""
        self.kernel = kernel
        return self

    def reset(self) -> None:
        """A chip reset: no channel configured (the wiring to the receivers stays)."""
        self.channels = {}

    def wire(self, pin: int, sink: Sink) -> None:
        """Connect a receiver (a device's data input) to ``pin``."""
        self.sinks[pin] = sink

    def init_channel(self, pin: int, resolution_hz: int) -> bool:
        """rmtInit for TX: a channel on ``pin`` ticking at ``resolution_hz``; False if none free."""
        if resolution_hz <= 0:
            return False
        if pin not in self.channels and len(self.channels) >= N_TX_CHANNELS:
            return False
        self.channels[pin] = RmtChannel(pin, int(resolution_hz))
        return True

    def wire_time_ns(self, pin: int, symbols: Sequence[Symbol]) -> int:
        """How long ``symbols`` take on the wire of ``pin``'s channel."""
        ch = self.channels[pin]
        ticks = 0
        for i, (_l0, d0, _l1, d1) in enumerate(symbols):
            if not (0 <= d0 <= MAX_DURATION_TICKS and 0 <= d1 <= MAX_DURATION_TICKS):
                raise ValueError(f"RMT symbol {i}: durations {d0}, {d1} are not 15-bit ticks")
            ticks += d0 + d1
        return ticks * 1_000_000_000 // ch.resolution_hz

    def transmitted(self, pin: int, symbols: Sequence[Symbol], start_ns: int) -> None:
        """The transmission that began at ``start_ns`` has ended: hand it to the receiver."""
        ch = self.channels[pin]
        self.frames += 1
        self.busy_ns += self.wire_time_ns(pin, symbols)
        sink = self.sinks.get(pin)
        if sink is not None:
            sink(tuple(symbols), start_ns, 1_000_000_000 // ch.resolution_hz)


__all__ = ["MAX_DURATION_TICKS", "RMT", "RmtChannel", "Symbol"]
