"""SparkFun VL53L5CX library, upper half: the `SparkFun_VL53L5CX` wrapper LidarLib calls.

`begin` makes new IO and device objects on every call (the firmware leaks them on a retry),
probes, reads device and revision IDs (rejecting only when *both* are wrong, as the library
does), then runs the full ULD init with its firmware download. The IO and platform layers are in
`services.drivers.vl53l5cx_platform`.
"""

from __future__ import annotations

from typing import Any

from emu.arduino import Wire
from services.drivers import vl53l5cx_uld as uld
from services.drivers.vl53l5cx_platform import (
    DEFAULT_ADDRESS,
    RdByte,
    SparkFun_VL53L5CX_IO,
    VL53L5CX_Platform,
    WrByte,
)


class SparkFun_VL53L5CX:
    """SparkFun's `SparkFun_VL53L5CX` class (the calls LidarLib makes)."""

    def __init__(self) -> None:
        self._sensor: SparkFun_VL53L5CX_IO | None = None
        self.Dev: uld.VL53L5CX_Configuration | None = None
        self.lastError = 0

    def begin(self, address: int = DEFAULT_ADDRESS, wirePort: Any = Wire) -> bool:
        """Probe, device/revision ID check, full ULD init (firmware download included)."""
        self._sensor = SparkFun_VL53L5CX_IO()            # new objects on every call (leak)
        self.Dev = uld.VL53L5CX_Configuration(VL53L5CX_Platform(address, self._sensor))
        if not self._sensor.begin(address, wirePort):
            return False
        deviceId, revisionId = self.get_device_id()
        if deviceId != uld.VL53L5CX_DEVICE_ID and revisionId != uld.VL53L5CX_REVISION_ID:
            return False                                 # only when both are wrong
        self.lastError = uld.vl53l5cx_init(self.Dev)
        return self.lastError == uld.VL53L5CX_STATUS_OK

    def get_device_id(self) -> tuple[int, int]:
        """Page 0, read 0x0000 and 0x0001, back to page 2."""
        assert self.Dev is not None
        p = self.Dev.platform
        WrByte(p, 0x7FFF, 0x00)
        _, dev_id = RdByte(p, 0x0000)
        _, rev_id = RdByte(p, 0x0001)
        WrByte(p, 0x7FFF, 0x02)
        return dev_id, rev_id

    def is_connected(self) -> bool:
        """Address-only probe."""
        return self._sensor is not None and self._sensor.is_connected()

    def set_resolution(self, resolution: int) -> bool:
        """16 (4x4) or 64 (8x8)."""
        self.lastError = uld.vl53l5cx_set_resolution(self.Dev, resolution)
        return self.lastError == 0

    def get_resolution(self) -> int:
        """Zones per frame, read back from the sensor."""
        self.lastError, res = uld.vl53l5cx_get_resolution(self.Dev)
        return res

    def set_ranging_frequency(self, frequency: int) -> bool:
        """FREQ_HZ; false when the sensor rejects it."""
        self.lastError = uld.vl53l5cx_set_ranging_frequency_hz(self.Dev, frequency)
        return self.lastError == 0

    def get_ranging_frequency(self) -> int:
        """FREQ_HZ read back."""
        self.lastError, f = uld.vl53l5cx_get_ranging_frequency_hz(self.Dev)
        return f

    def start_ranging(self) -> bool:
        """Start a ranging session."""
        self.lastError = uld.vl53l5cx_start_ranging(self.Dev)
        return self.lastError == 0

    def stop_ranging(self) -> bool:
        """Stop ranging."""
        self.lastError = uld.vl53l5cx_stop_ranging(self.Dev)
        return self.lastError == 0

    def is_data_ready(self) -> bool:
        """One data-ready check (4-byte read at 0x0000)."""
        self.lastError, ready = uld.vl53l5cx_check_data_ready(self.Dev)
        return bool(ready)

    def get_ranging_data(self, pRangingData: uld.VL53L5CX_ResultsData) -> bool:
        """Read and parse one results block."""
        self.lastError = uld.vl53l5cx_get_ranging_data(self.Dev, pRangingData)
        return self.lastError == 0
