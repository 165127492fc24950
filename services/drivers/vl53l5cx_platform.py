"""SparkFun VL53L5CX library, lower half: the IO layer on Wire and the ULD platform layer.

IO (SparkFun_VL53L5CX_IO): address-only probe; WrMulti in chunks of <= 30 data bytes, each its own
transaction with an explicit index (previous + 30); WrByte [idx_hi, idx_lo, v]; RdByte = index
write with STOP then a 1-byte read; RdMulti = index write ending in a repeated START, then
ceil(n/32) reads of <= 32 bytes with no new index. Platform (platform.cpp): RdByte never
reports an error, RdMulti reports success even when a chunk returns nothing (the buffer keeps
its old bytes), a NACK on a write (or on the STOP-terminated index write) gives status 255.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from emu.arduino import Wire, delay

I2C_BUFFER_LENGTH = 32             # SparkFun_VL53L5CX_Library_Constants.h
WR_CHUNK = I2C_BUFFER_LENGTH - 2
RD_CHUNK = I2C_BUFFER_LENGTH
DEFAULT_ADDRESS = 0x29


class SparkFun_VL53L5CX_IO:
    """Register access over Wire for one sensor."""

    def __init__(self) -> None:
        self._address = DEFAULT_ADDRESS
        self._i2cPort: Any = Wire

    def begin(self, address: int, wirePort: Any) -> bool:
        """Bind and probe."""
        self._address = address
        self._i2cPort = wirePort
        return self.is_connected()

    def is_connected(self) -> bool:
        """Address-only write ACKed."""
        w = self._i2cPort
        w.beginTransmission(self._address)
        return w.endTransmission() == 0

    def write_multiple_bytes(self, registerAddress: int, buffer: bytes | bytearray,
                           bufferSize: int) -> bool:
        """Chunks of <= 30 bytes, each [idx_hi, idx_lo, data...] with STOP; stops at a NACK."""
        w = self._i2cPort
        addr = self._address
        reg = registerAddress
        mv = memoryview(buffer)
        pos = 0
        while pos < bufferSize:
            n = bufferSize - pos
            if n > WR_CHUNK:
                n = WR_CHUNK
            w.beginTransmission(addr)
            w.write(reg >> 8 & 0xFF)
            w.write(reg & 0xFF)
            w.write(mv[pos:pos + n])
            if w.endTransmission() != 0:
                return False
            pos += n
            reg += n
        return True

    def read_multiple_bytes(self, registerAddress: int, buffer: bytearray, bufferSize: int) -> bool:
        """Index write (repeated START) then <= 32-byte reads; short chunks leave old bytes."""
        w = self._i2cPort
        addr = self._address
        w.beginTransmission(addr)
        w.write(registerAddress >> 8 & 0xFF)
        w.write(registerAddress & 0xFF)
        if w.endTransmission(False) != 0:
            return False
        requestFrom, readBytes = w.requestFrom, w.readBytes
        pos = 0
        while pos < bufferSize:
            n = bufferSize - pos
            if n > RD_CHUNK:
                n = RD_CHUNK
            got = requestFrom(addr, n)
            if got:
                buffer[pos:pos + got] = readBytes(got)
            pos += n
        return True

    def read_single_byte(self, registerAddress: int) -> int:
        """Index write with STOP, then a 1-byte read (0 if nothing came)."""
        w = self._i2cPort
        w.beginTransmission(self._address)
        w.write(registerAddress >> 8 & 0xFF)
        w.write(registerAddress & 0xFF)
        w.endTransmission()
        w.requestFrom(self._address, 1)
        return w.read() if w.available() else 0

    def write_single_byte(self, registerAddress: int, value: int) -> bool:
        """[idx_hi, idx_lo, value] with STOP."""
        w = self._i2cPort
        w.beginTransmission(self._address)
        w.write(registerAddress >> 8 & 0xFF)
        w.write(registerAddress & 0xFF)
        w.write(value & 0xFF)
        return w.endTransmission() == 0


# ---- platform.cpp ----------------------------------------------------------------------------

@dataclass
class VL53L5CX_Platform:
    """The ULD's platform struct: the address and the IO object."""

    address: int = DEFAULT_ADDRESS
    _i2cPort: SparkFun_VL53L5CX_IO | None = None


def RdByte(p_platform: VL53L5CX_Platform, RegisterAdress: int) -> tuple[int, int]:
    """(status, value); never reports an error."""
    io = p_platform._i2cPort
    assert io is not None
    return 0, io.read_single_byte(RegisterAdress)


def WrByte(p_platform: VL53L5CX_Platform, RegisterAdress: int, value: int) -> int:
    """Single-byte write; 255 on NACK."""
    io = p_platform._i2cPort
    assert io is not None
    return 0 if io.write_single_byte(RegisterAdress, value) else 255


def RdMulti(p_platform: VL53L5CX_Platform, RegisterAdress: int, p_values: bytearray,
            size: int) -> int:
    """Multi-byte read into p_values[0:size]."""
    io = p_platform._i2cPort
    assert io is not None
    return 0 if io.read_multiple_bytes(RegisterAdress, p_values, size) else 255


def WrMulti(p_platform: VL53L5CX_Platform, RegisterAdress: int, p_values: bytes | bytearray,
            size: int) -> int:
    """Multi-byte write in 30-byte chunks; 255 on NACK."""
    io = p_platform._i2cPort
    assert io is not None
    return 0 if io.write_multiple_bytes(RegisterAdress, p_values, size) else 255


def SwapBuffer(buffer: bytearray, size: int) -> None:
    """Reverse each 4-byte group of buffer[0:size] in place."""
    n = size & ~3
    b = bytes(buffer[0:n])
    buffer[0:n:4], buffer[1:n:4], buffer[2:n:4], buffer[3:n:4] = \
        b[3:n:4], b[2:n:4], b[1:n:4], b[0:n:4]


def WaitMs(p_platform: VL53L5CX_Platform, TimeMs: int) -> int:
    """delay(ms) (yields)."""
    delay(TimeMs)
    return 0
