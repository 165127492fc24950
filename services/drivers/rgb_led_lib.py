"""RgbLedLib.h: the one WS2812 on GPIO4 through Adafruit_NeoPixel (NEO_GRB, 800 kHz).

Red and green are swapped before they reach the library (svc-vision.md section 9.1): the
library is told GRB, the part on the board takes its bytes in R, G, B order, and the swap makes
the two agree, so the LED shows the colour asked for. Every `set` is a `show()`.
"""

from __future__ import annotations

from services.config.robot_config import ROBOT_CONFIG
from services.drivers.adafruit_neopixel import NEO_GRB, NEO_KHZ800, Adafruit_NeoPixel

BOARD_LED_ORDER = "RGB"
"""Byte order of the board's part (what the red/green swap matches; devices/ws2812.py)."""


class RgbLedLib:
    """One pixel: begin (cleared), set(r, g, b), off."""

    def __init__(self, pin: int = ROBOT_CONFIG.pins.rgb_led_data) -> None:
        self.pin = pin
        self.pixel = Adafruit_NeoPixel(1, pin, NEO_GRB + NEO_KHZ800)

    def begin(self) -> None:
        """Start the library and show black."""
        self.pixel.begin()
        self.pixel.clear()
        self.pixel.show()

    def set(self, r: int, g: int, b: int) -> None:
        """Show (r, g, b): handed to the library as (g, r, b)."""
        self.pixel.setPixelColor(0, g, r, b)
        self.pixel.show()

    def off(self) -> None:
        """Black."""
        self.set(0, 0, 0)


__all__ = ["BOARD_LED_ORDER", "RgbLedLib"]
