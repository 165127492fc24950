"""The subset of Bosch's BMI2/BMI270 API that the SparkFun wrapper uses (bmi2.c, bmi270.c).

Ported from the behaviour in dev-bmi270.md section 4: every access goes through the `read`/`write`
callbacks of the device struct and is followed by `delay_us(450)` while the API believes
advanced power save is on, `delay_us(2)` otherwise; the API's APS flag follows the last value it
wrote to PWR_CONF (updated after that write's delay); writes with APS on go one byte per access.
The init sequence is the spec's table: chip ID, soft reset, APS off, config load off, 256 x
(INIT_ADDR, 32-byte INIT_DATA), config load on, APS on + 20 ms, INTERNAL_STATUS, gyro
cross-sensitivity from feature page 0, sensor enable, sensor config reads.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from services.drivers import blobs

BMI2_OK = 0
BMI2_E_NULL_PTR = -1
BMI2_E_COM_FAIL = -2
BMI2_E_DEV_NOT_FOUND = -3
BMI2_E_INVALID_SENSOR = -8
BMI2_E_CONFIG_LOAD = -9
BMI2_E_INVALID_INPUT = -20
BMI2_INTF_RET_SUCCESS = 0

BMI270_CHIP_ID = 0x24
BMI2_CHIP_ID_ADDR = 0x00
BMI2_STATUS_ADDR = 0x03
BMI2_INTERNAL_STATUS_ADDR = 0x21
BMI2_FEAT_PAGE_ADDR = 0x2F
BMI2_FEATURES_REG_ADDR = 0x30
BMI2_ACC_CONF_ADDR = 0x40
BMI2_GYR_CONF_ADDR = 0x42
BMI2_INIT_CTRL_ADDR = 0x59
BMI2_INIT_ADDR_0 = 0x5B
BMI2_INIT_DATA_ADDR = 0x5E
BMI2_PWR_CONF_ADDR = 0x7C
BMI2_PWR_CTRL_ADDR = 0x7D
BMI2_CMD_REG_ADDR = 0x7E
BMI2_SOFT_RESET_CMD = 0xB6
BMI2_POWER_SAVE_MODE_DELAY_IN_US = 450
BMI2_NORMAL_MODE_DELAY_IN_US = 2
BMI2_SOFT_RESET_DELAY_US = 2000
BMI2_CONFIG_LOAD_DELAY_US = 20000
BMI2_CONFIG_LOAD_SUCCESS = 0x01
BMI2_CONFIG_LOAD_STATUS_MASK = 0x0F
BMI2_FEAT_SIZE_IN_BYTES = 16
BMI2_GYR_CAS_BYTE = 12
BMI2_DISABLE, BMI2_ENABLE = 0, 1
BMI2_ACCEL, BMI2_GYRO = 0, 1
BMI2_ACC_GYR_AUX_SENSORTIME_LEN = 24
BMI2_I2C_INTF = 1

BMI270_CONFIG_SIZE = 8192
#: the 8 KiB configuration image (placeholder unless $BUGBOT_BMI270_CONFIG names the genuine one)
bmi270_config_file: bytes = blobs.load("bmi270 config", BMI270_CONFIG_SIZE, "BUGBOT_BMI270_CONFIG")


@dataclass
class Bmi2SensAxesData:
    """bmi2_sens_axes_data: one sensor's raw x, y, z and the burst's sensor time."""

    x: int = 0
    y: int = 0
    z: int = 0
    virt_sens_time: int = 0


@dataclass
class Bmi2SensorData:
    """bmi2_sensor_data: the parsed 24-byte burst."""

    status: int = 0
    acc: Bmi2SensAxesData = field(default_factory=Bmi2SensAxesData)
    gyr: Bmi2SensAxesData = field(default_factory=Bmi2SensAxesData)
    aux_data: bytes = b""
    sens_time: int = 0


@dataclass
class Bmi2SensConfig:
    """bmi2_sens_config for the accelerometer or gyroscope."""

    type: int
    odr: int = 0
    bwp: int = 0
    filter_perf: int = 0
    range: int = 0
    noise_perf: int = 0


ReadFn = Callable[[int, bytearray, int, Any], int]
WriteFn = Callable[[int, bytes, int, Any], int]


@dataclass
class Bmi2Dev:
    """struct bmi2_dev: interface callbacks and the API's own state."""

    read: ReadFn
    write: WriteFn
    delay_us: Callable[[int, Any], None]
    intf_ptr: Any = None
    intf: int = BMI2_I2C_INTF
    read_write_len: int = 32
    config_file_ptr: bytes | None = None
    config_size: int = 0
    chip_id: int = 0
    aps_status: int = BMI2_ENABLE
    intf_rslt: int = 0
    dummy_byte: int = 0
    gyr_cross_sens_zx: int = 0
    sens_en_stat: int = 0
    # the API's stack buffers for reads: never cleared, so a short read leaves stale bytes
    scratch: bytearray = field(default_factory=lambda: bytearray(64))
    burst: bytearray = field(default_factory=lambda: bytearray(24))


def bmi2_get_regs(reg_addr: int, data: bytearray, length: int, dev: Bmi2Dev) -> int:
    """Read `length` bytes at reg_addr into data; delay by the recorded APS state."""
    temp = dev.scratch
    if len(temp) < length:
        temp.extend(bytes(length - len(temp)))
    dev.intf_rslt = dev.read(reg_addr, temp, length, dev.intf_ptr)
    if dev.aps_status == BMI2_ENABLE:
        dev.delay_us(BMI2_POWER_SAVE_MODE_DELAY_IN_US, dev.intf_ptr)
    else:
        dev.delay_us(BMI2_NORMAL_MODE_DELAY_IN_US, dev.intf_ptr)
    if dev.intf_rslt != BMI2_INTF_RET_SUCCESS:
        return BMI2_E_COM_FAIL
    data[0:length] = temp[0:length]
    return BMI2_OK


def bmi2_set_regs(reg_addr: int, data: bytes, length: int, dev: Bmi2Dev) -> int:
    """Write data at reg_addr (one byte per access while APS is on); track the APS flag."""
    if dev.aps_status == BMI2_ENABLE:
        for i in range(length):
            dev.intf_rslt = dev.write(reg_addr + i, data[i:i + 1], 1, dev.intf_ptr)
            dev.delay_us(BMI2_POWER_SAVE_MODE_DELAY_IN_US, dev.intf_ptr)
            if dev.intf_rslt != BMI2_INTF_RET_SUCCESS:
                break
    else:
        dev.intf_rslt = dev.write(reg_addr, bytes(data[:length]), length, dev.intf_ptr)
        dev.delay_us(BMI2_NORMAL_MODE_DELAY_IN_US, dev.intf_ptr)
    if dev.intf_rslt != BMI2_INTF_RET_SUCCESS:
        return BMI2_E_COM_FAIL
    if reg_addr == BMI2_PWR_CONF_ADDR:
        dev.aps_status = BMI2_ENABLE if data[0] & 0x01 else BMI2_DISABLE
    return BMI2_OK


def bmi2_soft_reset(dev: Bmi2Dev) -> int:
    """CMD = 0xB6, 2 ms, APS flag on, then the configuration upload and its status check."""
    rslt = bmi2_set_regs(BMI2_CMD_REG_ADDR, bytes([BMI2_SOFT_RESET_CMD]), 1, dev)
    dev.delay_us(BMI2_SOFT_RESET_DELAY_US, dev.intf_ptr)
    dev.aps_status = BMI2_ENABLE
    if rslt == BMI2_OK:
        rslt = bmi2_write_config_file(dev)
    if rslt == BMI2_OK:
        dev.sens_en_stat = 0
    return rslt


def bmi2_set_adv_power_save(enable: int, dev: Bmi2Dev) -> int:
    """Read-modify-write of PWR_CONF bit 0."""
    reg = bytearray(1)
    rslt = bmi2_get_regs(BMI2_PWR_CONF_ADDR, reg, 1, dev)
    if rslt == BMI2_OK:
        v = (reg[0] & ~0x01 & 0xFF) | (enable & 0x01)
        rslt = bmi2_set_regs(BMI2_PWR_CONF_ADDR, bytes([v]), 1, dev)
        if rslt != BMI2_OK:
            rslt = BMI2_E_COM_FAIL
    return rslt


def _set_config_load(enable: int, dev: Bmi2Dev) -> int:
    reg = bytearray(1)
    rslt = bmi2_get_regs(BMI2_INIT_CTRL_ADDR, reg, 1, dev)
    if rslt == BMI2_OK:
        v = (reg[0] & ~0x01 & 0xFF) | (enable & 0x01)
        rslt = bmi2_set_regs(BMI2_INIT_CTRL_ADDR, bytes([v]), 1, dev)
    return rslt


def _upload_file(config_data: bytes, index: int, write_len: int, dev: Bmi2Dev) -> int:
    addr = bytes([(index // 2) & 0x0F, ((index // 2) >> 4) & 0xFF])
    rslt = bmi2_set_regs(BMI2_INIT_ADDR_0, addr, 2, dev)
    if rslt == BMI2_OK:
        rslt = bmi2_set_regs(BMI2_INIT_DATA_ADDR, config_data, write_len, dev)
    return rslt


def _write_config_file(dev: Bmi2Dev) -> int:
    image = dev.config_file_ptr or b""
    size = dev.config_size
    step = dev.read_write_len
    rslt = bmi2_set_adv_power_save(BMI2_DISABLE, dev)
    if rslt == BMI2_OK:
        rslt = _set_config_load(BMI2_DISABLE, dev)
        if rslt == BMI2_OK:
            if size % step == 0:
                index = 0
                while index < size and rslt == BMI2_OK:
                    rslt = _upload_file(image[index:index + step], index, step, dev)
                    index += step
            else:
                # not taken here (8192 % 32 == 0): whole chunks, then 2-byte chunks
                whole = size - size % step
                index = 0
                while index < whole and rslt == BMI2_OK:
                    rslt = _upload_file(image[index:index + step], index, step, dev)
                    index += step
                while index < size and rslt == BMI2_OK:
                    rslt = _upload_file(image[index:index + 2], index, 2, dev)
                    index += 2
            if rslt == BMI2_OK:
                rslt = _set_config_load(BMI2_ENABLE, dev)
                if rslt == BMI2_OK:
                    rslt = bmi2_set_adv_power_save(BMI2_ENABLE, dev)
                    dev.delay_us(BMI2_CONFIG_LOAD_DELAY_US, dev.intf_ptr)
    return rslt


def bmi2_get_internal_status(status: bytearray, dev: Bmi2Dev) -> int:
    """INTERNAL_STATUS (0x21)."""
    return bmi2_get_regs(BMI2_INTERNAL_STATUS_ADDR, status, 1, dev)


def bmi2_write_config_file(dev: Bmi2Dev) -> int:
    """Upload the image, then require INTERNAL_STATUS.message == init_ok."""
    if dev.config_file_ptr is None or dev.config_size == 0:
        return BMI2_OK
    if dev.read_write_len % 2:
        dev.read_write_len -= 1
    dev.read_write_len = max(dev.read_write_len, 2)
    rslt = _write_config_file(dev)
    if rslt == BMI2_OK:
        st = bytearray(1)
        rslt = bmi2_get_internal_status(st, dev)
        if rslt == BMI2_OK and (st[0] & BMI2_CONFIG_LOAD_STATUS_MASK) != BMI2_CONFIG_LOAD_SUCCESS:
            rslt = BMI2_E_CONFIG_LOAD
    return rslt


def bmi2_sec_init(dev: Bmi2Dev) -> int:
    """Chip ID check, then the soft reset with the configuration upload."""
    chip = bytearray(1)
    rslt = bmi2_get_regs(BMI2_CHIP_ID_ADDR, chip, 1, dev)
    if rslt != BMI2_OK:
        return rslt
    if chip[0] != BMI270_CHIP_ID:
        return BMI2_E_DEV_NOT_FOUND
    dev.chip_id = chip[0]
    return bmi2_soft_reset(dev)


def _get_gyro_cross_sense(dev: Bmi2Dev) -> int:
    aps = dev.aps_status
    rslt = BMI2_OK
    if aps == BMI2_ENABLE:
        rslt = bmi2_set_adv_power_save(BMI2_DISABLE, dev)
    if rslt == BMI2_OK:
        rslt = bmi2_set_regs(BMI2_FEAT_PAGE_ADDR, b"\x00", 1, dev)
        feat = bytearray(BMI2_FEAT_SIZE_IN_BYTES)
        if rslt == BMI2_OK:
            rslt = bmi2_get_regs(BMI2_FEATURES_REG_ADDR, feat, BMI2_FEAT_SIZE_IN_BYTES, dev)
        if rslt == BMI2_OK:
            c = feat[BMI2_GYR_CAS_BYTE] & 0x7F
            dev.gyr_cross_sens_zx = c - 128 if c & 0x40 else c
    if rslt == BMI2_OK and aps == BMI2_ENABLE:
        rslt = bmi2_set_adv_power_save(BMI2_ENABLE, dev)
    return rslt


def bmi270_init(dev: Bmi2Dev) -> int:
    """bmi270_init: chip ID, reset + config upload, gyro cross-sensitivity."""
    if dev is None:
        return BMI2_E_NULL_PTR
    dev.chip_id = 0
    if dev.config_file_ptr is None:
        dev.config_file_ptr = bmi270_config_file
    dev.config_size = len(dev.config_file_ptr)
    rslt = bmi2_sec_init(dev)
    if rslt == BMI2_OK:
        rslt = _get_gyro_cross_sense(dev)
    return rslt


def bmi270_sensor_enable(sens_list: list[int], dev: Bmi2Dev) -> int:
    """Read-modify-write of PWR_CTRL: acc_en (bit 2), gyr_en (bit 1)."""
    mask = 0
    for s in sens_list:
        if s == BMI2_ACCEL:
            mask |= 0x04
        elif s == BMI2_GYRO:
            mask |= 0x02
        else:
            return BMI2_E_INVALID_SENSOR
    reg = bytearray(1)
    rslt = bmi2_get_regs(BMI2_PWR_CTRL_ADDR, reg, 1, dev)
    if rslt == BMI2_OK:
        rslt = bmi2_set_regs(BMI2_PWR_CTRL_ADDR, bytes([reg[0] | mask]), 1, dev)
        if rslt == BMI2_OK:
            dev.sens_en_stat |= mask
    return rslt


def bmi270_get_sensor_config(configs: list[Bmi2SensConfig], dev: Bmi2Dev) -> int:
    """ACC_CONF/ACC_RANGE and GYR_CONF/GYR_RANGE, each followed by an APS re-enable."""
    aps = dev.aps_status
    rslt = BMI2_OK
    for cfg in configs:
        reg = bytearray(2)
        addr = BMI2_ACC_CONF_ADDR if cfg.type == BMI2_ACCEL else BMI2_GYR_CONF_ADDR
        rslt = bmi2_get_regs(addr, reg, 2, dev)
        if rslt != BMI2_OK:
            return rslt
        cfg.odr = reg[0] & 0x0F
        cfg.bwp = (reg[0] >> 4) & 0x03 if cfg.type == BMI2_GYRO else (reg[0] >> 4) & 0x07
        cfg.filter_perf = reg[0] >> 7
        cfg.noise_perf = (reg[0] >> 6) & 0x01
        cfg.range = reg[1] & (0x03 if cfg.type == BMI2_ACCEL else 0x07)
        if aps == BMI2_ENABLE:
            rslt = bmi2_set_adv_power_save(BMI2_ENABLE, dev)
            if rslt != BMI2_OK:
                return rslt
    if aps == BMI2_ENABLE:
        rslt = bmi2_set_adv_power_save(BMI2_ENABLE, dev)
    return rslt


def _sat16(v: int) -> int:
    return -32768 if v < -32768 else 32767 if v > 32767 else v


_BURST = struct.Struct("<B8x6hBBB")


def bmi2_get_sensor_data(data: Bmi2SensorData, dev: Bmi2Dev) -> int:
    """One 24-byte burst from STATUS; gyro x cross-sensitivity compensated (gx - c*gz/512)."""
    buf = dev.burst
    rslt = bmi2_get_regs(BMI2_STATUS_ADDR, buf, BMI2_ACC_GYR_AUX_SENSORTIME_LEN, dev)
    if rslt != BMI2_OK:
        return rslt
    status, ax, ay, az, gx, gy, gz, s0, s1, s2 = _BURST.unpack_from(buf)
    st = s0 | s1 << 8 | s2 << 16
    data.status = status
    data.aux_data = bytes(buf[1:9])
    data.sens_time = st
    a, g = data.acc, data.gyr
    a.x, a.y, a.z, a.virt_sens_time = ax, ay, az, st
    c = dev.gyr_cross_sens_zx
    corr = (abs(c * gz) // 512) * (1 if c * gz >= 0 else -1)      # C division truncates
    g.x, g.y, g.z, g.virt_sens_time = _sat16(gx - corr), gy, gz, st
    return BMI2_OK
