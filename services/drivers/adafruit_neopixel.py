"""Adafruit_NeoPixel on arduino-esp32 3.x: the pixel buffer and show() over the RMT.

A pixel is stored in the buffer in the strip's wire order (NEO_GRB: green, red, blue).
`show()` first waits, busy, until 300 us have passed since the previous show ended (the
library's latch wait, `canShow`), then the ESP32 output routine takes the library's show mutex
(the output is serialised, the buffer is not: firmware-locking.md section 1), sets up the RMT
channel on the first show (10 MHz ticks), turns every bit into one RMT symbol (0: 4 ticks high,
8 low; 1: 8 high, 4 low = 1.2 us a bit, inside the WS2812's +-150 ns) and writes them, waiting
for the wire (24 bits = 28.8 us for one pixel).
"""

from __future__ import annotations

from typing import Any

from emu.arduino import delayMicroseconds, micros
from emu.esp32_hal_rmt import (
    RMT_MEM_NUM_BLOCKS_1,
    RMT_TX_MODE,
    RMT_WAIT_FOR_EVER,
    rmtInit,
    rmtWrite,
)
from emu.freertos import (
    cpu_us,
    portMAX_DELAY,
    vQueueAddToRegistry,
    xSemaphoreCreateMutex,
    xSemaphoreGive,
    xSemaphoreTake,
)
from emu.kernel import current_kernel

NEO_KHZ800 = 0x0000
NEO_GRB = (1 << 6) | (1 << 4) | (0 << 2) | 2  # rOffset 1, gOffset 0, bOffset 2
NEO_RGB = (0 << 6) | (0 << 4) | (1 << 2) | 2
LATCH_US = 300
RMT_TICK_HZ = 10_000_000
BIT0 = (1, 4, 0, 8)
BIT1 = (1, 8, 0, 4)
SYMBOL_BUILD_US = 0.08  # per bit: shift, test, store one 32-bit symbol (~20 cycles)


def _show_mutex() -> Any:
    """The library's static show mutex (created on first use, per boot)."""
    k = current_kernel()
    m = k.locals.get("Adafruit_NeoPixel.show_mutex")
    if m is None:
        m = k.locals["Adafruit_NeoPixel.show_mutex"] = xSemaphoreCreateMutex()
        vQueueAddToRegistry(m, "Adafruit_NeoPixel show_mutex")
    return m


def _rmt_ready() -> set[int]:
    """Pins whose RMT channel the library set up in this boot."""
    return current_kernel().locals.setdefault("Adafruit_NeoPixel.rmt_pins", set())


class Adafruit_NeoPixel:  # noqa: N801 - the library's class name
    """A strip of ``n`` pixels on ``pin`` (one pixel on the BugBot)."""

    def __init__(self, n: int, pin: int, type_: int = NEO_GRB + NEO_KHZ800) -> None:
        self.num_leds = int(n)
        self.pin = int(pin)
        self.r_off = (type_ >> 4) & 3
        self.g_off = (type_ >> 2) & 3
        self.b_off = type_ & 3
        self.pixels = bytearray(3 * self.num_leds)
        self.begun = False
        self.end_time_us: int | None = None

    def begin(self) -> None:
        """The data pin as an output, low."""
        self.begun = True

    def setPixelColor(self, i: int, r: int, g: int, b: int) -> None:  # noqa: N802
        """Store pixel ``i`` in wire order (out of range: ignored)."""
        if not 0 <= i < self.num_leds:
            return
        p = 3 * i
        self.pixels[p + self.r_off] = r & 0xFF
        self.pixels[p + self.g_off] = g & 0xFF
        self.pixels[p + self.b_off] = b & 0xFF

    def clear(self) -> None:
        """All pixels off (buffer only)."""
        self.pixels[:] = bytes(len(self.pixels))

    def canShow(self) -> bool:  # noqa: N802
        """True once 300 us have passed since the last show ended."""
        return self.end_time_us is None or micros() - self.end_time_us >= LATCH_US

    def show(self) -> None:
        """Latch wait, then the buffer out on the RMT."""
        if not self.begun:
            return
        if not self.canShow():
            assert self.end_time_us is not None
            delayMicroseconds(LATCH_US - (micros() - self.end_time_us))  # `while (!canShow());`
        self._esp_show()
        self.end_time_us = micros()

    def _esp_show(self) -> None:
        mtx = _show_mutex()
        xSemaphoreTake(mtx, portMAX_DELAY)
        ready = _rmt_ready()
        if self.pin not in ready and rmtInit(self.pin, RMT_TX_MODE, RMT_MEM_NUM_BLOCKS_1,
                                             RMT_TICK_HZ):
            ready.add(self.pin)
        symbols = [BIT1 if byte & (0x80 >> b) else BIT0 for byte in bytes(self.pixels)
                   for b in range(8)]
        cpu_us(SYMBOL_BUILD_US * len(symbols))
        if self.pin in ready:
            rmtWrite(self.pin, symbols, len(symbols), RMT_WAIT_FOR_EVER)
        xSemaphoreGive(mtx)


__all__ = ["Adafruit_NeoPixel", "NEO_GRB", "NEO_KHZ800", "NEO_RGB"]
