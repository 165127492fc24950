"""PixArt PMW3901 optical-flow sensor on SPI, register level, fed by the world's ground motion.

SPI protocol (PMW3901MB datasheet): mode 3, up to 2 MHz. In a CS-low frame the first byte is an
address; bit 7 set = write, and the next byte is the data; clear = read, and the data comes out
on the next byte, which the host may clock only ``T_SRAD_NS`` (35 us) after the address byte
(earlier, the chip has not fetched it: this model returns 0x00 and counts a timing violation).
Bytes after a pair start a new address. Address 0x16 (Motion_Burst) streams 12 bytes instead.

Registers: Product_ID 0x00 = 0x49, Revision_ID 0x01, Inverse_Product_ID 0x5F = 0xB6; Motion
0x02 (bit 7 MOT: motion since the last read), Delta_X_L/H 0x03/0x04, Delta_Y_L/H 0x05/0x06 (int16
counts), Squal 0x07, RawData_Sum 0x08, Maximum/Minimum_RawData 0x09/0x0A, Shutter_Lower/Upper
0x0B/0x0C; Power_Up_Reset 0x3A (write 0x5A), Shutdown 0x3B (write 0xB6). Reading Motion (or a
burst) latches the motion accumulated since the previous latch into the delta registers and
clears the accumulator; the deltas saturate at int16. Any other register is plain storage (the
datasheet's performance-optimisation writes land there).

Ground motion: at each latch the world is advanced to the latch time and the displacement of the
sensor's ground spot (``offset_mm`` from the robot centre, body frame) since the previous latch
is turned into counts: ``counts = d / height * COUNTS_PER_RAD`` in the body frame at the mean
yaw, X along the robot's forward axis and Y to its left (the mounting is this model's choice:
no spec gives it). Fractions carry over, so counts add up to the true path. ``COUNTS_PER_RAD`` =
35 px / 42 deg x 10 counts per pixel ~ 477.5: the array and field of view are the datasheet's,
the 10 counts per pixel is Bitcraze's measured figure for their flow deck (an estimate here).
Below the datasheet's 80 mm working distance the image is out of focus: SQUAL falls to 0 and
no motion is reported.
"""

from __future__ import annotations

import math
from typing import Any

from devices.spi_bus import SPIDevice

PRODUCT_ID, REVISION_ID, INVERSE_PRODUCT_ID = 0x49, 0x00, 0xB6
REG_PRODUCT_ID, REG_REVISION_ID, REG_MOTION = 0x00, 0x01, 0x02
REG_DELTA_X_L, REG_DELTA_X_H, REG_DELTA_Y_L, REG_DELTA_Y_H = 0x03, 0x04, 0x05, 0x06
REG_SQUAL, REG_RAW_SUM, REG_RAW_MAX, REG_RAW_MIN = 0x07, 0x08, 0x09, 0x0A
REG_SHUTTER_LOWER, REG_SHUTTER_UPPER = 0x0B, 0x0C
REG_MOTION_BURST, REG_POWER_UP_RESET, REG_SHUTDOWN = 0x16, 0x3A, 0x3B
REG_INVERSE_PRODUCT_ID = 0x5F
RESET_VALUE, SHUTDOWN_VALUE = 0x5A, 0xB6
MOT = 0x80
T_SRAD_NS = 35_000
MAX_HZ = 2_000_000
MIN_HEIGHT_MM = 80.0
PIXELS, FOV_DEG, COUNTS_PER_PIXEL = 35, 42.0, 10
COUNTS_PER_RAD = PIXELS / math.radians(FOV_DEG) * COUNTS_PER_PIXEL
#: what a textured floor in focus gives (estimates; only SQUAL's 0 when out of focus matters)
SQUAL_IN_FOCUS, RAW_SUM, RAW_MAX, RAW_MIN, SHUTTER = 0x58, 0x60, 0xA0, 0x20, 0x0120
BURST_LEN = 12


def _int16(v: int) -> int:
    return max(-32768, min(32767, v))


class PMW3901(SPIDevice):
    """Register-level PMW3901 on a CS pin, sensing the ground under the robot."""

    name = "pmw3901"
    mode = 3
    max_hz = MAX_HZ

    def __init__(self, world: Any, cs_pin: int, *, height_mm: float = MIN_HEIGHT_MM,
                 offset_mm: tuple[float, float] = (0.0, 0.0)) -> None:
        super().__init__(cs_pin)
        if not height_mm > 0:
            raise ValueError(f"PMW3901 height_mm must be positive, not {height_mm}")
        self.world = world
        self.height_mm = float(height_mm)
        self.offset_mm = (float(offset_mm[0]), float(offset_mm[1]))
        self.timing_violations = 0
        self.latches = 0
        self._power_on()

    # ---- state ----------------------------------------------------------------------------
    def _power_on(self) -> None:
        self.regs = bytearray(256)
        self.regs[REG_PRODUCT_ID] = PRODUCT_ID
        self.regs[REG_REVISION_ID] = REVISION_ID
        self.regs[REG_INVERSE_PRODUCT_ID] = INVERSE_PRODUCT_ID
        self.shutdown = False
        self._acc = [0.0, 0.0]  # counts accumulated since the last latch (with fractions)
        self._last = self._spot() if self.world is not None else None
        self._frame: list[Any] = []
        self._burst: bytes | None = None
        self._addr_end = 0

    def _spot(self) -> tuple[float, float, float]:
        p = self.world.pose()
        c, s = math.cos(p.yaw_rad), math.sin(p.yaw_rad)
        ox, oy = self.offset_mm
        return p.x_mm + c * ox - s * oy, p.y_mm + s * ox + c * oy, p.yaw_rad

    @property
    def in_focus(self) -> bool:
        """Whether the floor is inside the working range (80 mm and beyond)."""
        return self.height_mm >= MIN_HEIGHT_MM

    def _integrate(self, t_ns: int) -> None:
        """Add the ground spot's motion since the last look to the accumulator."""
        if self.world is None:
            return
        self.world.advance_to(t_ns)
        x, y, yaw = self._spot()
        if self._last is None:
            self._last = (x, y, yaw)
            return
        x0, y0, yaw0 = self._last
        self._last = (x, y, yaw)
        if self.shutdown or not self.in_focus:
            return
        dx, dy = x - x0, y - y0
        mid = yaw0 + math.remainder(yaw - yaw0, 2 * math.pi) / 2
        c, s = math.cos(mid), math.sin(mid)
        k = COUNTS_PER_RAD / self.height_mm
        self._acc[0] += (c * dx + s * dy) * k
        self._acc[1] += (-s * dx + c * dy) * k

    def _latch(self, t_ns: int) -> None:
        self._integrate(t_ns)
        out = []
        for i in (0, 1):
            whole = math.trunc(self._acc[i])
            self._acc[i] -= whole
            out.append(_int16(whole))
        dx, dy = out
        r = self.regs
        r[REG_DELTA_X_L], r[REG_DELTA_X_H] = dx & 0xFF, (dx >> 8) & 0xFF
        r[REG_DELTA_Y_L], r[REG_DELTA_Y_H] = dy & 0xFF, (dy >> 8) & 0xFF
        r[REG_MOTION] = (r[REG_MOTION] & 0x7F) | (MOT if (dx or dy) else 0)
        focus = self.in_focus and not self.shutdown
        r[REG_SQUAL] = SQUAL_IN_FOCUS if focus else 0
        r[REG_RAW_SUM], r[REG_RAW_MAX], r[REG_RAW_MIN] = RAW_SUM, RAW_MAX, RAW_MIN
        r[REG_SHUTTER_LOWER], r[REG_SHUTTER_UPPER] = SHUTTER & 0xFF, SHUTTER >> 8
        self.latches += 1

    # ---- SPI ------------------------------------------------------------------------------
    def select(self, t_ns: int) -> None:
        self._frame = []
        self._burst = None

    def deselect(self, t_ns: int) -> None:
        self._frame = []
        self._burst = None

    def exchange(self, mosi: int, t_start_ns: int, t_end_ns: int) -> int:
        if self._burst is not None:
            i = len(self._frame)
            self._frame.append(mosi)
            return self._burst[i] if i < len(self._burst) else 0x00
        if not self._frame:  # an address byte
            self._frame = [mosi]
            self._addr_end = t_end_ns
            return 0x00
        addr = self._frame[0]
        self._frame = []
        if addr & 0x80:  # write
            self._write(addr & 0x7F, mosi, t_end_ns)
            return 0x00
        if t_start_ns - self._addr_end < T_SRAD_NS:
            self.timing_violations += 1
            return 0x00
        if addr == REG_MOTION_BURST:
            self._latch(t_start_ns)
            r = self.regs
            self._burst = bytes((r[REG_MOTION], 0x00, r[REG_DELTA_X_L], r[REG_DELTA_X_H],
                                 r[REG_DELTA_Y_L], r[REG_DELTA_Y_H], r[REG_SQUAL],
                                 r[REG_RAW_SUM], r[REG_RAW_MAX], r[REG_RAW_MIN],
                                 r[REG_SHUTTER_UPPER], r[REG_SHUTTER_LOWER]))
            self._frame = [mosi]
            return self._burst[0]
        return self._read(addr, t_start_ns)

    def _read(self, reg: int, t_ns: int) -> int:
        if reg == REG_MOTION:
            self._latch(t_ns)
        return self.regs[reg]

    def _write(self, reg: int, value: int, t_ns: int) -> None:
        if reg == REG_POWER_UP_RESET:
            if value == RESET_VALUE:
                self._power_on()
                if self.world is not None:
                    self.world.advance_to(t_ns)
                    self._last = self._spot()
            return
        if reg == REG_SHUTDOWN:
            if value == SHUTDOWN_VALUE:
                self._integrate(t_ns)
                self.shutdown = True
            return
        if reg in (REG_PRODUCT_ID, REG_REVISION_ID, REG_INVERSE_PRODUCT_ID):
            return  # read-only
        self.regs[reg] = value
