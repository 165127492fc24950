"""GroundSensorsLib: PMW3901 optical-flow sensors on SPI (seed: "experimental").

The firmware compiles ``lib/drivers/GroundSensorsLib.cpp`` but never instantiates it
(firmware-tasks.md section 8 item 1), and it prints nothing (serial-log.md); no config key
enables it (firmware-config.md). So it is off: nothing in setup() or any task starts it, and
the assembly wires the chip only when asked (``build_robot(ground_sensors=True)``).

The spec does not give the file's code, so this port follows the PMW3901's documented SPI
protocol with the timing Arduino PMW3901 drivers use: per register access a transaction at
2 MHz, mode 3, CS low, 50 us, the address byte, 50 us (the datasheet's t_SRAD is 35 us), the
data byte, then for a read 100 us before CS high and for a write 50 us before CS high and
200 us after it (the datasheet's t_SWW/t_SWR are 45 us). ``begin`` pulses CS, writes
Power_Up_Reset (0x3A <- 0x5A), waits 5 ms, checks Product_ID 0x49 and its inverse 0xB6 and
reads Motion and the four delta registers once to clear them. ``read_motion_count`` reads
Motion (which latches) and the deltas: int16 counts since the previous read. All the waits are
busy-waits (delayMicroseconds) and every byte is a polled transfer, so a read of one sensor
costs its task about 1.1 ms of CPU. (The vendor's performance-optimisation register table is
not written: its values are not in the spec.)
"""

from __future__ import annotations

from collections.abc import Sequence

from emu.arduino import HIGH, LOW, OUTPUT, delay, delayMicroseconds, digitalWrite, pinMode
from emu.spi import MSBFIRST, SPI, SPI_MODE3, SPISettings

SPI_CLOCK_HZ = 2_000_000
PRODUCT_ID, INVERSE_PRODUCT_ID = 0x49, 0xB6
REG_PRODUCT_ID, REG_MOTION, REG_INVERSE_PRODUCT_ID, REG_POWER_UP_RESET = 0x00, 0x02, 0x5F, 0x3A
REG_DELTA_X_L, REG_DELTA_X_H, REG_DELTA_Y_L, REG_DELTA_Y_H = 0x03, 0x04, 0x05, 0x06
RESET_VALUE = 0x5A
CS_SETUP_US, ADDR_DATA_US, READ_HOLD_US, WRITE_HOLD_US, WRITE_GAP_US = 50, 50, 100, 50, 200
RESET_WAIT_MS = 5
CS_PULSE_MS = 1
#: the sensor's chip select: no pin is free on the XIAO; the spec names none, so GPIO44
#: (RobotConfig's int_in, otherwise only floated before sleep) is this port's choice
DEFAULT_CS_PIN = 44


def _s16(lo: int, hi: int) -> int:
    v = (hi << 8) | lo
    return v - 0x10000 if v & 0x8000 else v


class PMW3901Sensor:
    """One PMW3901 behind its CS pin."""

    def __init__(self, cs_pin: int) -> None:
        self.cs_pin = cs_pin
        self._settings = SPISettings(SPI_CLOCK_HZ, MSBFIRST, SPI_MODE3)

    def register_write(self, reg: int, value: int) -> None:
        """One register write frame."""
        SPI.beginTransaction(self._settings)
        digitalWrite(self.cs_pin, LOW)
        delayMicroseconds(CS_SETUP_US)
        SPI.transfer((reg | 0x80) & 0xFF)
        SPI.transfer(value & 0xFF)
        delayMicroseconds(WRITE_HOLD_US)
        digitalWrite(self.cs_pin, HIGH)
        SPI.endTransaction()
        delayMicroseconds(WRITE_GAP_US)

    def register_read(self, reg: int) -> int:
        """One register read frame."""
        SPI.beginTransaction(self._settings)
        digitalWrite(self.cs_pin, LOW)
        delayMicroseconds(CS_SETUP_US)
        SPI.transfer(reg & 0x7F)
        delayMicroseconds(ADDR_DATA_US)
        value = SPI.transfer(0)
        delayMicroseconds(READ_HOLD_US)
        digitalWrite(self.cs_pin, HIGH)
        SPI.endTransaction()
        return int(value)

    def begin(self) -> bool:
        """Reset the chip and check its identity."""
        pinMode(self.cs_pin, OUTPUT)
        for level in (HIGH, LOW, HIGH):
            digitalWrite(self.cs_pin, level)
            delay(CS_PULSE_MS)
        self.register_write(REG_POWER_UP_RESET, RESET_VALUE)
        delay(RESET_WAIT_MS)
        pid = self.register_read(REG_PRODUCT_ID)
        inv = self.register_read(REG_INVERSE_PRODUCT_ID)
        if pid != PRODUCT_ID or inv != INVERSE_PRODUCT_ID:
            return False
        for reg in (REG_MOTION, REG_DELTA_X_L, REG_DELTA_X_H, REG_DELTA_Y_L, REG_DELTA_Y_H):
            self.register_read(reg)
        return True

    def read_motion_count(self) -> tuple[int, int]:
        """Counts moved since the previous read: (delta_x, delta_y)."""
        self.register_read(REG_MOTION)
        xl = self.register_read(REG_DELTA_X_L)
        xh = self.register_read(REG_DELTA_X_H)
        yl = self.register_read(REG_DELTA_Y_L)
        yh = self.register_read(REG_DELTA_Y_H)
        return _s16(xl, xh), _s16(yl, yh)


class GroundSensorsLib:
    """The robot's ground-facing flow sensors on the shared SPI bus."""

    def __init__(self, cs_pins: Sequence[int] = (DEFAULT_CS_PIN,)) -> None:
        if not cs_pins:
            raise ValueError("GroundSensorsLib needs at least one CS pin")
        self.sensors = [PMW3901Sensor(p) for p in cs_pins]
        self.ok: list[bool] = [False] * len(self.sensors)

    def begin(self) -> bool:
        """Start SPI and every sensor; true if all answered."""
        if not SPI.begin():
            return False
        self.ok = [s.begin() for s in self.sensors]
        return all(self.ok)

    def read_motion(self, index: int = 0) -> tuple[int, int] | None:
        """The counts of sensor ``index`` since its previous read (None if it failed begin)."""
        if not 0 <= index < len(self.sensors):
            raise IndexError(f"no ground sensor {index}; there are {len(self.sensors)}")
        if not self.ok[index]:
            return None
        return self.sensors[index].read_motion_count()
