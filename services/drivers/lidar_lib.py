"""LidarLib: the firmware's VL53L5CX wrapper (svc-lidar-pose.md section 2, LidarLib.cpp).

begin: presence probe (5 tries, 10 ms after each failure, the 5th too), SparkFun begin (3 tries,
60 ms after each failure, new objects each time), 8x8, 100 ms, resolution read-back must be 64,
15 Hz (a rejection is only logged), row. Serial lines as serial-log.md lists them (the three
``ll_log`` lines only while ``LL_DEBUG`` is on, as by default). get_grid polls data-ready
every 1 ms up to a timeout, reads the block and keeps distance where the target status is 5
or 9, else 0. The caller holds the I2C mutex throughout (LidarService).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from emu.arduino import Serial, Wire, delay, millis
from services.drivers.sparkfun_vl53l5cx import SparkFun_VL53L5CX
from services.drivers.vl53l5cx_uld import VL53L5CX_ResultsData
from services.util.c_printf import serial_printf

LIDAR_ADDR = 0x29
PROBE_TRIES = 5
PROBE_GAP_MS = 10
BEGIN_TRIES = 3
BEGIN_RETRY_MS = 60
SETTLE_MS = 100
ZONES = 64
VALID_STATUS = (5, 9)
LL_DEBUG = 1  # LidarLib.cpp:3-6: on unless defined at build time


def ll_log(s: str) -> None:
    """LidarLib's debug print (a Serial.println while LL_DEBUG is non-zero)."""
    if LL_DEBUG:
        Serial.println(s)


@dataclass
class LidarCalib:
    """Mounting and angle-model calibration (LidarLib.h defaults)."""

    fov_deg: float = 45.0
    x_off_mm: float = 0.0
    y_off_mm: float = 0.0
    z_off_mm: float = 100.0
    yaw_off_deg: float = 180.0
    flip_lr: bool = True
    az_scale: float = 0.5
    az_offset_deg: float = 0.0
    use_lut: bool = False
    lut_deg: list[float] = field(default_factory=lambda: [-26.25, -18.75, -11.25, -3.75,
                                                          3.75, 11.25, 18.75, 26.25])


class LidarLib:
    """VL53L5CX 8x8 ranging for LidarService."""

    def __init__(self, row: int = 1, hz: int = 15, addr: int = LIDAR_ADDR) -> None:
        self._addr = addr
        self._row = row
        self._hz = hz
        self._started = False
        self._sensor: SparkFun_VL53L5CX | None = None
        self._data = VL53L5CX_ResultsData()
        self.cal = LidarCalib()
        self._wire: Any = Wire

    # ---- bring-up -----------------------------------------------------------------------------
    def begin(self, wire: Any = Wire) -> bool:
        """Probe, SparkFun begin with retries, 8x8, read-back, 15 Hz, row."""
        self._wire = wire
        seen = False
        for _ in range(PROBE_TRIES):
            wire.beginTransmission(self._addr)
            seen = wire.endTransmission() == 0
            if seen:
                break
            delay(PROBE_GAP_MS)  # also after the 5th failure (svc-lidar-pose.md 2.3 is silent)
        if not seen:
            ll_log("[LidarLib] probe 0x29 failed")
            return False
        ok = False
        for _ in range(BEGIN_TRIES):
            self._sensor = SparkFun_VL53L5CX()
            ok = self._sensor.begin(self._addr, wire)
            if ok:
                break
            delay(BEGIN_RETRY_MS)
        if not ok:
            ll_log("[LidarLib] _tof.begin() failed")
            return False
        s = self._sensor
        if not s.set_resolution(ZONES):
            ll_log("[LidarLib] setResolution(64) FAILED \u2014 check sensor FW / I2C")
            return False
        delay(SETTLE_MS)
        res = s.get_resolution() & 0xFF
        serial_printf("[LidarLib] resolution after set: %d (%s)\r\n", res,
                      "8x8 OK" if res == ZONES else "STILL 4x4 \u2014 setResolution ignored!")
        if res != ZONES:
            return False
        if not s.set_ranging_frequency(self._hz):
            serial_printf("[LidarLib] setRangingFrequency(%d) rejected \u2014 sensor max may be "
                          "lower\r\n", self._hz)
        self.set_row(self._row)
        serial_printf("[LidarLib] begin ok \u2014 8x8 mode, %d Hz\r\n", self._hz)
        return True

    def set_ranging_frequency(self, hz: int) -> bool:
        """Store hz and ask the sensor; a rejection is only logged."""
        self._hz = hz & 0xFF
        ok = self._sensor is not None and self._sensor.set_ranging_frequency(self._hz)
        if not ok:
            serial_printf("[LidarLib] setRangingFrequency(%d) rejected by sensor\r\n", self._hz)
        return ok

    def set_row(self, r: int) -> None:
        """Strip row, clamped to 0..7."""
        self._row = max(0, min(7, int(r)))

    def row(self) -> int:
        """Selected strip row."""
        return self._row

    def hz(self) -> int:
        """The stored frequency (what was asked, not what the sensor took)."""
        return self._hz

    def start(self) -> None:
        """start_ranging once (its result ignored)."""
        if not self._started and self._sensor is not None:
            self._sensor.start_ranging()
        self._started = True

    def stop(self) -> None:
        """stop_ranging if started."""
        if self._started and self._sensor is not None:
            self._sensor.stop_ranging()
        self._started = False

    def started(self) -> bool:
        """Ranging requested."""
        return self._started

    # ---- frames -------------------------------------------------------------------------------
    def get_grid(self, out: list[int], timeout_ms: int | None = None) -> bool:
        """Wait for a frame (1 ms polls up to timeout_ms; one check if None) and fill 64 zones."""
        if not self._started or self._sensor is None:
            return False
        s = self._sensor
        if timeout_ms is None:
            if not s.is_data_ready():
                return False
        else:
            t0 = millis()
            while not s.is_data_ready():
                if millis() - t0 >= timeout_ms:
                    return False
                delay(1)
        d = self._data
        if not s.get_ranging_data(d):
            return False
        dist, status = d.distance_mm, d.target_status
        for i in range(ZONES):
            out[i] = dist[i] if status[i] in VALID_STATUS else 0
        return True

    def get_measurements(self, out4: list[int]) -> bool:
        """Row strip, columns 0, 2, 4, 6 (unused by the firmware)."""
        g = [0] * ZONES
        if not self.get_grid(g):
            return False
        for i in range(4):
            out4[i] = g[self._row * 8 + 2 * i]
        return True

    # ---- calibration and angles ---------------------------------------------------------------
    def set_calibration(self, fov_deg: float, x_off_mm: float, y_off_mm: float, z_off_mm: float,
                       yaw_off_deg: float, flip_lr: bool) -> None:
        """Mounting calibration (LidarService installs 60, 40, 0, 50, 0, false)."""
        c = self.cal
        c.fov_deg, c.x_off_mm, c.y_off_mm, c.z_off_mm = fov_deg, x_off_mm, y_off_mm, z_off_mm
        c.yaw_off_deg, c.flip_lr = yaw_off_deg, flip_lr

    def set_azimuth_straightening(self, scale: float, offset_deg: float) -> None:
        """Azimuth model scale and offset."""
        self.cal.az_scale, self.cal.az_offset_deg = scale, offset_deg

    def set_use_lut(self, on: bool) -> None:
        """Use the per-column azimuth table."""
        self.cal.use_lut = on

    def elevation_rad(self, r: int) -> float:
        """theta(r) = -F/2 + (7 - r + 0.5) F/8."""
        f = math.radians(self.cal.fov_deg)
        return -f / 2 + (7 - r + 0.5) * f / 8

    def azimuth_rad(self, c: int) -> float:
        """LUT or -F_eff/2 + (c + 0.5) F_eff/8 + offset."""
        cal = self.cal
        off = math.radians(cal.az_offset_deg)
        if cal.use_lut:
            return math.radians(cal.lut_deg[c]) + off if 0 <= c < 8 else off
        fe = math.radians(cal.fov_deg) * cal.az_scale
        return -fe / 2 + (c + 0.5) * fe / 8 + off
