"""SparkFun BMI270 Arduino library: the Bosch API on Arduino Wire (I2C only).

Register write: one transaction [reg, data...] with STOP. Register read: two transactions,
[reg] with STOP then a read of n bytes; only the bytes received are copied (a short read is not
an error: the API then parses whatever its buffer held). Delays are `delayMicroseconds`
(busy-waits, inside the caller's bus lock). Scaling: gyro dps = raw * 125 * 2^(4-range) / 32768,
accel g = raw * (2 << range) / 32768 (dev-bmi270.md section 6).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from emu.arduino import Wire, delayMicroseconds
from services.drivers import bmi270_api as api

BMI2_I2C_PRIM_ADDR = 0x68
BMI2_I2C_SEC_ADDR = 0x69


@dataclass
class BMI270_SensorData:
    """The wrapper's public sample: accel in g, gyro in dps, sensor time in ms."""

    accelX: float = 0.0
    accelY: float = 0.0
    accelZ: float = 0.0
    gyroX: float = 0.0
    gyroY: float = 0.0
    gyroZ: float = 0.0
    sensorTimeMillis: float = 0.0


@dataclass
class _InterfaceData:
    i2cAddress: int
    i2cPort: Any


def _read_registers(reg: int, data: bytearray, length: int, intf: _InterfaceData) -> int:
    wire = intf.i2cPort
    wire.beginTransmission(intf.i2cAddress)
    wire.write(reg)
    if wire.endTransmission() != 0:
        return api.BMI2_E_COM_FAIL
    n = wire.requestFrom(intf.i2cAddress, length)
    got = wire.readBytes(min(n, length))          # only the bytes received are copied
    data[0:len(got)] = got
    return api.BMI2_OK


def _write_registers(reg: int, data: bytes, length: int, intf: _InterfaceData) -> int:
    wire = intf.i2cPort
    wire.beginTransmission(intf.i2cAddress)
    wire.write(reg)
    wire.write(bytes(data[:length]))
    if wire.endTransmission() != 0:
        return api.BMI2_E_COM_FAIL
    return api.BMI2_OK


def _us_delay(period_us: int, intf: Any) -> None:
    delayMicroseconds(period_us)


class BMI270:
    """SparkFun `BMI270` class (the parts this firmware uses)."""

    def __init__(self) -> None:
        self.data = BMI270_SensorData()
        self.sensor: api.Bmi2Dev | None = None
        self._intf: _InterfaceData | None = None
        self.accRange = 0
        self.gyrRange = 0
        self._raw = api.Bmi2SensorData()

    def begin_i2c(self, address: int = BMI2_I2C_PRIM_ADDR, wirePort: Any = Wire) -> int:
        """Bind to Wire at `address` and run begin()."""
        if address not in (BMI2_I2C_PRIM_ADDR, BMI2_I2C_SEC_ADDR):
            return api.BMI2_E_INVALID_INPUT
        self._intf = _InterfaceData(address, wirePort)
        self.sensor = api.Bmi2Dev(read=_read_registers, write=_write_registers,
                                  delay_us=_us_delay, intf_ptr=self._intf,
                                  intf=api.BMI2_I2C_INTF)
        return self.begin()

    def begin(self) -> int:
        """bmi270_init, enable accel + gyro, read their configs for the scale factors."""
        dev = self.sensor
        assert dev is not None
        dev.read_write_len = 32
        dev.config_file_ptr = None
        err = api.bmi270_init(dev)
        if err != api.BMI2_OK:
            return err
        err = api.bmi270_sensor_enable([api.BMI2_ACCEL, api.BMI2_GYRO], dev)
        if err != api.BMI2_OK:
            return err
        cfgs = [api.Bmi2SensConfig(api.BMI2_ACCEL), api.Bmi2SensConfig(api.BMI2_GYRO)]
        err = api.bmi270_get_sensor_config(cfgs, dev)
        if err != api.BMI2_OK:
            return err
        self.accRange = cfgs[0].range
        self.gyrRange = cfgs[1].range
        return api.BMI2_OK

    def get_sensor_data(self) -> int:
        """One burst read; converts into `data` (g, dps, ms)."""
        dev = self.sensor
        if dev is None:
            return api.BMI2_E_NULL_PTR
        raw = self._raw
        err = api.bmi2_get_sensor_data(raw, dev)
        if err != api.BMI2_OK:
            return err
        acc_scale = (2 << self.accRange) / 32768.0
        gyr_scale = 125.0 * (1 << (4 - self.gyrRange)) / 32768.0 if self.gyrRange <= 4 else 0.0
        d = self.data
        d.accelX = raw.acc.x * acc_scale
        d.accelY = raw.acc.y * acc_scale
        d.accelZ = raw.acc.z * acc_scale
        d.gyroX = raw.gyr.x * gyr_scale
        d.gyroY = raw.gyr.y * gyr_scale
        d.gyroZ = raw.gyr.z * gyr_scale
        d.sensorTimeMillis = raw.sens_time * 1000 * 0.0000390625
        return api.BMI2_OK
