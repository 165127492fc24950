"""WS2812 RGB LED (one pixel), at its data input: 800 kHz NRZ bits, reset latch, colour state.

Datasheet timing: a 0 bit is 0.40 us high then 0.85 us low, a 1 bit 0.80 us high then 0.45 us
low, each level +-150 ns; a low line of at least 50 us (RES) ends a frame and the pixel shows
the first 24 bits it took since the last reset, most significant bit first, in the part's byte
order (the datasheet's GRB; ``order`` names another part). Bits past the first 24 pass on to
DOUT (no next pixel here). A symbol outside the tolerances is counted in ``bad_symbols`` and
ends the pixel's reading of that frame. The colour shows from the end of the frame plus RES
(``rgb``, ``history``); it is published as ``signal`` events (`<name>.r/g/b`) at the frame's end.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

T0H_NS, T0L_NS, T1H_NS, T1L_NS = 400, 850, 800, 450
TOLERANCE_NS = 150
RESET_NS = 50_000
BITS_PER_PIXEL = 24


class WS2812:
    """One WS2812 pixel: the bits it took, its colour and when it changed."""

    def __init__(self, name: str = "ws2812", order: str = "GRB") -> None:
        if sorted(order) != ["B", "G", "R"]:
            raise ValueError(f"WS2812 byte order {order!r} is not a permutation of 'RGB'")
        self.name = name
        self.order = order
        self.kernel: Any = None
        self._bits: list[int] = []
        self._last_end_ns: int | None = None
        self._shown: tuple[int, int, int] = (0, 0, 0)
        self._pending: tuple[int, tuple[int, int, int]] | None = None
        self.frames = 0
        self.bad_symbols = 0
        self.passed_bits = 0
        self.history: list[tuple[int, tuple[int, int, int]]] = []

    def attach(self, kernel: Any) -> None:
        """Give the pixel the kernel (its clock and event sink)."""
        self.kernel = kernel

    def _now(self) -> int:
        return int(getattr(self.kernel, "now_ns", 0))

    @staticmethod
    def _bit(high_ns: int, low_ns: int) -> int | None:
        """1, 0, or None for a symbol outside the datasheet tolerances."""
        def near(x: int, want: int) -> bool:
            return abs(x - want) <= TOLERANCE_NS
        if near(high_ns, T1H_NS) and near(low_ns, T1L_NS):
            return 1
        if near(high_ns, T0H_NS) and near(low_ns, T0L_NS):
            return 0
        return None

    def receive(self, symbols: Sequence[tuple[int, int, int, int]], start_ns: int,
                tick_ns: int) -> None:
        """A stream of RMT symbols on DIN that began at ``start_ns`` (the line then stays low)."""
        self._settle(start_ns)
        if self._last_end_ns is None or start_ns - self._last_end_ns >= RESET_NS:
            self._bits = []  # a reset preceded this frame: the pixel reads afresh
        t = start_ns
        reading = len(self._bits) < BITS_PER_PIXEL
        for l0, d0, l1, d1 in symbols:
            high, low = (d0 * tick_ns, d1 * tick_ns) if l0 and not l1 else (-1, -1)
            t += (d0 + d1) * tick_ns
            if not reading:
                self.passed_bits += 1
                continue
            bit = self._bit(high, low)
            if bit is None:
                self.bad_symbols += 1
                reading = False
                continue
            self._bits.append(bit)
            if len(self._bits) >= BITS_PER_PIXEL:
                reading = False
        self._last_end_ns = t
        self.frames += 1
        if len(self._bits) >= BITS_PER_PIXEL:
            colour = self._decode(self._bits[:BITS_PER_PIXEL])
            self._pending = (t + RESET_NS, colour)
            k = self.kernel
            if k is not None and getattr(k, "wants_events", True):
                for c, v in zip("rgb", colour, strict=True):
                    k.event("signal", name=f"{self.name}.{c}", value=v)

    def _decode(self, bits: list[int]) -> tuple[int, int, int]:
        octets = [int("".join(map(str, bits[i:i + 8])), 2) for i in (0, 8, 16)]
        by = dict(zip(self.order, octets, strict=True))
        return by["R"], by["G"], by["B"]

    def _settle(self, now: int) -> None:
        p = self._pending
        if p is None or now < p[0]:
            return
        self._pending = None
        if p[1] == self._shown:
            return
        self._shown = p[1]
        self.history.append(p)

    @property
    def rgb(self) -> tuple[int, int, int]:
        """The colour the pixel shows now."""
        self._settle(self._now())
        return self._shown

    def rgb_at(self, t_ns: int) -> tuple[int, int, int]:
        """The colour the pixel showed at ``t_ns`` (from its history)."""
        self._settle(self._now())
        shown = (0, 0, 0)
        for t, c in self.history:
            if t > t_ns:
                break
            shown = c
        return shown


__all__ = ["RESET_NS", "T0H_NS", "T0L_NS", "T1H_NS", "T1L_NS", "WS2812"]
