"""Bosch BMI270 IMU at 0x68, register level, as the SparkFun/Bosch stack drives it (dev-bmi270.md).

Register pointer kept across STOP (a read starts at the register of the latest write);
auto-increment with INIT_DATA (0x5E) and FIFO_DATA (0x26) trapping the address; soft reset;
advanced power save with its 450 us write spacing (early writes are dropped and counted); the
8 KiB configuration upload through INIT_ADDR/INIT_DATA checked for size, chunk order and
addresses (any image with the right layout is accepted, the genuine one is recognised by its
SHA-256); INIT_CTRL -> INTERNAL_STATUS after `init_latency_ns`; PWR_CTRL start-up times; gyro
200 Hz and accel 100 Hz sampled on the sensor-time grid (sample and hold), int16 two's complement
at 16.384 LSB/dps and 4096 LSB/g, chip Z inverted (gz = -yaw rate); a 24-bit sensor time at
39.0625 us/LSB; the datasheet error model of section 11, seeded.
"""

from __future__ import annotations

import hashlib
import math
import random
import struct
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from devices.i2c_bus import I2CDevice
from devices.regs import Reg, RegisterFile

BMI270_ADDR = 0x68
CHIP_ID = 0x24
CONFIG_SIZE = 8192
CONFIG_SHA256 = "2d75e68e343a13ff99be98261dfbd99d9e8c6f267da9e3c5aeb883276ad178db"
SENSORTIME_NS = 39_062.5            # 25.6 kHz
GYR_TICKS = 128                     # 200 Hz on the sensor-time grid
ACC_TICKS = 256                     # 100 Hz
GYR_STARTUP_NS = 45_000_000         # DS Table 3, tG,SU
ACC_STARTUP_NS = 2_000_000          # DS Table 2
ACCESS_AFTER_RESET_NS = 450_000     # DS section 4.4
APS_WRITE_SPACING_NS = 450_000      # tIDLE_wacc_sum
G = 9.80665

REGS = (
    Reg(0x00, "CHIP_ID", CHIP_ID, "R"),
    Reg(0x01, "ERR_REG", 0x00, "R"),
    Reg(0x02, "STATUS_RSVD", 0x00, "R"),
    Reg(0x03, "STATUS", 0x10, "R"),
    *(Reg(0x04 + i, f"DATA_{i}", 0x00, "R") for i in range(20)),
    Reg(0x18, "SENSORTIME_0", 0x00, "R"),
    Reg(0x19, "SENSORTIME_1", 0x00, "R"),
    Reg(0x1A, "SENSORTIME_2", 0x00, "R"),
    Reg(0x1B, "EVENT", 0x01, "R"),
    Reg(0x1C, "INT_STATUS_0", 0x00, "R"),
    Reg(0x1D, "INT_STATUS_1", 0x00, "R"),
    Reg(0x21, "INTERNAL_STATUS", 0x00, "R"),
    Reg(0x22, "TEMPERATURE_0", 0x00, "R"),
    Reg(0x23, "TEMPERATURE_1", 0x80, "R"),
    Reg(0x24, "FIFO_LENGTH_0", 0x00, "R"),
    Reg(0x25, "FIFO_LENGTH_1", 0x00, "R"),
    Reg(0x26, "FIFO_DATA", 0x00, "R"),
    Reg(0x2F, "FEAT_PAGE", 0x00, "RW", 0x07),
    *(Reg(0x30 + i, f"FEATURES_{i}", 0x00, "RW") for i in range(16)),
    Reg(0x40, "ACC_CONF", 0xA8, "RW"),
    Reg(0x41, "ACC_RANGE", 0x02, "RW", 0x03),
    Reg(0x42, "GYR_CONF", 0xA9, "RW"),
    Reg(0x43, "GYR_RANGE", 0x00, "RW", 0x0F),
    Reg(0x44, "AUX_CONF", 0x46, "RW"),
    Reg(0x45, "FIFO_DOWNS", 0x88, "RW"),
    Reg(0x46, "FIFO_WTM_0", 0x00, "RW"),
    Reg(0x47, "FIFO_WTM_1", 0x02, "RW"),
    Reg(0x48, "FIFO_CONFIG_0", 0x02, "RW"),
    Reg(0x49, "FIFO_CONFIG_1", 0x10, "RW"),
    Reg(0x4A, "SATURATION", 0x00, "R"),
    Reg(0x4B, "AUX_DEV_ID", 0x20, "RW"),
    Reg(0x4C, "AUX_IF_CONF", 0x83, "RW"),
    Reg(0x4D, "AUX_RD_ADDR", 0x42, "RW"),
    Reg(0x4E, "AUX_WR_ADDR", 0x4C, "RW"),
    Reg(0x4F, "AUX_WR_DATA", 0x02, "RW"),
    Reg(0x59, "INIT_CTRL", 0x00, "RW"),
    Reg(0x5B, "INIT_ADDR_0", 0x00, "RW", 0x0F),
    Reg(0x5C, "INIT_ADDR_1", 0x00, "RW"),
    Reg(0x5E, "INIT_DATA", 0x00, "RW"),
    Reg(0x5F, "INTERNAL_ERROR", 0x00, "R"),
    Reg(0x6C, "DRV", 0xFF, "RW"),
    Reg(0x7C, "PWR_CONF", 0x03, "RW", 0x07),
    Reg(0x7D, "PWR_CTRL", 0x00, "RW", 0x0F),
    Reg(0x7E, "CMD", 0x00, "W"),
)
TRAPS = (0x26, 0x5E)
CMD_SOFTRESET = 0xB6
DATA_LO, DATA_HI = 0x03, 0x1B          # STATUS .. SENSORTIME_2 (shadowed burst)
_DATA = struct.Struct("<hhhhhh")       # ACC_X .. GYR_Z at 0x0C


@dataclass
class Bmi270Errors:
    """Per-part error model (dev-bmi270.md section 11); `ideal()` turns every term off."""

    gyro_bias_dps: float = 0.5           # zero-rate offset, U(+-) per axis
    gyro_sens: float = 0.02              # sensitivity error, U(+-) per axis
    gyro_tco_dps_per_k: float = 0.015    # offset drift, U(+-) per axis
    gyro_noise_dps: float = 0.0877       # white noise rms per 200 Hz sample (DS Table 11)
    gyro_rw_dps_sqrt_s: float = 0.003    # slow random walk of the offset
    odr_error: float = 0.017             # sensor-time clock error, U(+-)
    acc_offset_g: float = 0.020
    acc_noise_g: float = 0.00106
    ambient_c: float = 25.0
    warmup_k: float = 10.0
    warmup_tau_s: float = 180.0

    @classmethod
    def ideal(cls) -> Bmi270Errors:
        """A noiseless, perfectly calibrated part (for exact tests)."""
        return cls(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 25.0, 0.0, 180.0)


class BMI270(I2CDevice):
    """Register-level BMI270 driven by the world's IMU truth."""

    name = "bmi270"

    # slots: many attributes; see emu.kernel.Kernel.__slots__ (CPython's fast attribute paths;
    # the base class's __dict__ takes the others)
    __slots__ = (
        "_acc_k", "_acc_k_read", "_acc_raw", "_acc_ready", "_cfg", "_cfg_bad",
        "_cfg_next", "_gyr_k", "_gyr_k_read", "_gyr_raw", "_gyr_ready", "_init_at",
        "_init_msg", "_last_write", "_pages", "_part", "_rate", "_rng", "_rw",
        "access_at", "aps_violations", "clock", "config_errors", "config_genuine",
        "enforce_aps", "errors", "gyr_cas", "init_latency_ns", "inits", "kernel",
        "powered", "ptr", "regs", "strict_config", "t_por", "world",
    )

    def __init__(self, world: Any = None, clock: Callable[[], int] | None = None, *,
                 address: int = BMI270_ADDR, rng: random.Random | None = None,
                 errors: Bmi270Errors | None = None, init_latency_ns: int = 10_000_000,
                 strict_config: bool = False, enforce_aps: bool = True, gyr_cas: int = 0) -> None:
        super().__init__(clock)
        self.addresses = (address,)
        self.world = world
        self.errors = errors if errors is not None else Bmi270Errors()
        self.init_latency_ns = init_latency_ns
        self.strict_config = strict_config
        self.enforce_aps = enforce_aps
        self.gyr_cas = gyr_cas & 0x7F
        self._rng = rng
        self._part: dict[str, Any] | None = None
        self._rate: float | None = None
        self.regs = RegisterFile(REGS)
        self.aps_violations = 0
        self.config_genuine = False
        self.config_errors: list[str] = []
        self.inits = 0
        self.power_on_reset(0)

    # ---- state ----------------------------------------------------------------------------
    def power_on_reset(self, t_ns: int) -> None:
        """POR / soft reset: reset values, config cleared, sensors off, sensor time restarts."""
        self.regs.reset()
        self.ptr = 0
        self.t_por = t_ns
        self.access_at = t_ns + ACCESS_AFTER_RESET_NS
        self._pages = [bytearray(16) for _ in range(8)]
        self._pages[0][12] = self.gyr_cas
        self._cfg = bytearray(CONFIG_SIZE)
        self._cfg_next = 0
        self._cfg_bad: list[str] = []
        self._init_at: int | None = None
        self._init_msg = 0x0
        self._gyr_ready: int | None = None
        self._acc_ready: int | None = None
        self._gyr_k = -1
        self._acc_k = -1
        self._gyr_k_read = -1
        self._acc_k_read = -1
        self._gyr_raw = (0, 0, 0)
        self._acc_raw = (0, 0, 0)
        self._rw = [0.0, 0.0, 0.0]
        self._last_write = -(10 ** 12)

    @property
    def aps(self) -> bool:
        """Advanced power save (PWR_CONF bit 0)."""
        return bool(self.regs.values[0x7C] & 0x01)

    @property
    def internal_status(self) -> int:
        """INTERNAL_STATUS as it reads now."""
        return self._internal_status(self.now())

    def _part_params(self) -> dict[str, Any]:
        if self._part is None:
            rng = self._rng
            if rng is None:
                k = self.kernel
                rng = k.rng(f"dev.bmi270.{self.addresses[0]:02x}") if k is not None \
                    else random.Random(0)
                self._rng = rng
            e = self.errors

            def u(a: float) -> float:
                return rng.uniform(-a, a) if a else 0.0

            self._part = {
                "bias": [u(e.gyro_bias_dps) for _ in range(3)],
                "sens": [u(e.gyro_sens) for _ in range(3)],
                "tco": [u(e.gyro_tco_dps_per_k) for _ in range(3)],
                "odr": u(e.odr_error),
                "acc_off": [u(e.acc_offset_g) for _ in range(3)],
            }
        return self._part

    def _st_per_ns(self) -> float:
        r = self._rate
        if r is None:
            r = self._rate = (1.0 + self._part_params()["odr"]) / SENSORTIME_NS
        return r

    def sensor_time(self, t_ns: int) -> int:
        """24-bit sensor time counter at t_ns."""
        return int((t_ns - self.t_por) * self._st_per_ns()) & 0xFFFFFF

    def temperature_c(self, t_ns: int) -> float:
        """Die temperature: ambient plus the first-order warm-up since power-on."""
        e = self.errors
        if not e.warmup_k:
            return e.ambient_c
        return e.ambient_c + e.warmup_k * (1.0 - math.exp(-(t_ns - self.t_por) * 1e-9
                                                          / e.warmup_tau_s))

    # ---- bus side ---------------------------------------------------------------------------
    def i2c_present(self, addr: int, t_ns: int) -> bool:
        """NACK during the 450 us after POR / soft reset."""
        return t_ns >= self.access_at

    def i2c_write(self, addr: int, data: bytes, t_ns: int) -> int:
        """Register write: first byte = register, then data with auto-increment."""
        if not data:
            return 0
        reg = data[0]
        self.ptr = reg
        if len(data) == 1:
            return 1
        if self.enforce_aps and self.aps and t_ns - self._last_write < APS_WRITE_SPACING_NS:
            self.aps_violations += 1
            self._last_write = t_ns
            if self.kernel is not None:
                self.kernel.event("bmi270_aps_violation", reg=reg, t_ns=t_ns)
            return len(data)
        self._last_write = t_ns
        if reg == 0x5E:
            self._upload(data[1:])
            return len(data)
        p = reg
        for v in data[1:]:
            self._write_reg(p, v, t_ns)
            if p not in TRAPS:
                p = (p + 1) & 0xFF
        return len(data)

    def i2c_read(self, addr: int, n: int, t_ns: int) -> bytes:
        """Burst read from the pointer; the data block is one consistent snapshot."""
        p = self.ptr
        end = p + n
        vals = self.regs.values
        if p < DATA_HI and end > DATA_LO:
            self._refresh_data(t_ns)
        if p <= 0x23 and end > 0x21:
            vals[0x21] = self._internal_status(t_ns)
            self._refresh_temp(t_ns)
        if p < 0x40 and end > 0x30:
            vals[0x30:0x40] = self._pages[vals[0x2F] & 7]
        for trap in TRAPS:
            if p <= trap < end:
                break
        else:
            trap = None
        if trap is not None:
            out = bytes(vals[p:trap + 1]) + bytes([vals[trap]]) * (end - trap - 1)
        elif end <= 256:
            out = bytes(vals[p:end])
        else:
            out = bytes(vals[p:]) + bytes(end - 256)
        if p <= 0x7E < end:
            out = out[:0x7E - p] + b"\x00" + out[0x7E - p + 1:]
        return out

    # ---- registers ----------------------------------------------------------------------------
    def _write_reg(self, a: int, v: int, t: int) -> None:
        regs = self.regs
        if a == 0x7E:
            if v == CMD_SOFTRESET:
                self.power_on_reset(t)
                if self.kernel is not None:
                    self.kernel.event("bmi270_softreset", t_ns=t)
            return
        if 0x30 <= a <= 0x3F:
            self._pages[regs.values[0x2F] & 7][a - 0x30] = v
            return
        old = regs.values[a]
        new = regs.store(a, v)
        if a == 0x59 and new & 1 and not old & 1 and self._init_at is None:
            self._start_init(t)
        elif a == 0x7D:
            self._set_power_ctrl(old, new, t)

    def _start_init(self, t: int) -> None:
        layout_ok = self._cfg_next == CONFIG_SIZE and not self._cfg_bad
        digest = hashlib.sha256(self._cfg).hexdigest()
        self.config_genuine = layout_ok and digest == CONFIG_SHA256
        ok = layout_ok and (self.config_genuine or not self.strict_config)
        self.config_errors = list(self._cfg_bad)
        if self._cfg_next != CONFIG_SIZE:
            self.config_errors.append(f"uploaded {self._cfg_next} of {CONFIG_SIZE} bytes")
        if self.strict_config and not self.config_genuine:
            self.config_errors.append("image is not the genuine BMI270 config (SHA-256)")
        self._init_at = t + self.init_latency_ns
        self._init_msg = 0x1 if ok else 0x2
        self.inits += 1
        if self.kernel is not None:
            self.kernel.event("bmi270_init_ctrl", ok=ok, genuine=self.config_genuine,
                              errors=len(self.config_errors))

    def _internal_status(self, t: int) -> int:
        if self._init_at is None or t < self._init_at:
            return 0x0
        return self._init_msg

    def _upload(self, payload: bytes) -> None:
        vals = self.regs.values
        word = ((vals[0x5C] << 4) | (vals[0x5B] & 0x0F))
        p = 2 * word
        n = len(payload)
        bad = self._cfg_bad
        if vals[0x59] & 1 or self._init_at is not None:
            bad.append(f"INIT_DATA written with INIT_CTRL=1 at byte {p}")
            return
        if self.aps:
            bad.append(f"INIT_DATA burst at byte {p} with advanced power save on")
            return
        if p != self._cfg_next:
            bad.append(f"chunk at byte {p}, expected {self._cfg_next}")
        if p + n > CONFIG_SIZE:
            bad.append(f"chunk at byte {p} (+{n}) beyond {CONFIG_SIZE}")
            n = max(0, CONFIG_SIZE - p)
        self._cfg[p:p + n] = payload[:n]
        self._cfg_next = p + n
        vals[0x5E] = payload[-1] if payload else vals[0x5E]

    def _set_power_ctrl(self, old: int, new: int, t: int) -> None:
        if new & 0x02 and not old & 0x02:
            self._gyr_ready = t + GYR_STARTUP_NS
        elif not new & 0x02:
            self._gyr_ready = None
        if new & 0x04 and not old & 0x04:
            self._acc_ready = t + ACC_STARTUP_NS
        elif not new & 0x04:
            self._acc_ready = None

    # ---- sampling ---------------------------------------------------------------------------
    def _refresh_data(self, t: int) -> None:
        vals = self.regs.values
        rate = self._st_per_ns()
        st = int((t - self.t_por) * rate)
        status = 0x10
        if self._gyr_ready is not None and t >= self._gyr_ready:
            k = st // GYR_TICKS
            if self.t_por + k * GYR_TICKS / rate >= self._gyr_ready:
                if k != self._gyr_k:
                    self._gen_gyro(k, self.t_por + k * GYR_TICKS / rate)
                if k != self._gyr_k_read:
                    status |= 0x40
                self._gyr_k_read = k
        if self._acc_ready is not None and t >= self._acc_ready:
            k = st // ACC_TICKS
            if self.t_por + k * ACC_TICKS / rate >= self._acc_ready:
                if k != self._acc_k:
                    self._gen_accel(k, self.t_por + k * ACC_TICKS / rate)
                if k != self._acc_k_read:
                    status |= 0x80
                self._acc_k_read = k
        vals[0x03] = status
        _DATA.pack_into(vals, 0x0C, *self._acc_raw, *self._gyr_raw)
        st &= 0xFFFFFF
        vals[0x18] = st & 0xFF
        vals[0x19] = (st >> 8) & 0xFF
        vals[0x1A] = st >> 16

    def _refresh_temp(self, t: int) -> None:
        vals = self.regs.values
        if self._gyr_ready is None and not vals[0x7D] & 0x08:
            vals[0x22], vals[0x23] = 0x00, 0x80
            return
        raw = max(-32767, min(32767, round((self.temperature_c(t) - 23.0) * 512)))
        vals[0x22], vals[0x23] = raw & 0xFF, (raw >> 8) & 0xFF

    def _truth(self, tk: float) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        w = self.world
        if w is None:
            return (0.0, 0.0, 0.0), (0.0, 0.0, G)
        w.advance_to(int(tk))
        gyro, acc = w.imu_truth()
        return tuple(gyro), tuple(acc)  # type: ignore[return-value]

    def _gen_gyro(self, k: int, tk: float) -> None:
        part = self._part_params()
        e = self.errors
        rng = self._rng
        assert rng is not None
        (wx, wy, wz), _ = self._truth(tk)
        d = 57.29577951308232
        n_steps = k - self._gyr_k if self._gyr_k >= 0 else 1
        self._gyr_k = k
        sens, bias, tco = part["sens"], part["bias"], part["tco"]
        dtemp = self.temperature_c(int(tk)) - e.ambient_c if e.warmup_k else 0.0
        lsb = 16.384 * (1 << min(self.regs.values[0x43] & 0x07, 4))
        rw = self._rw
        gauss = rng.gauss
        if e.gyro_rw_dps_sqrt_s:
            s = e.gyro_rw_dps_sqrt_s * math.sqrt(max(n_steps, 1) * 0.005)
            rw[0] += gauss(0.0, s)
            rw[1] += gauss(0.0, s)
            rw[2] += gauss(0.0, s)
        sn = e.gyro_noise_dps
        nx, ny, nz = (gauss(0.0, sn), gauss(0.0, sn), gauss(0.0, sn)) if sn else (0.0, 0.0, 0.0)
        x = (wx * d * (1.0 + sens[0]) + bias[0] + tco[0] * dtemp + rw[0] + nx) * lsb
        y = (-wy * d * (1.0 + sens[1]) + bias[1] + tco[1] * dtemp + rw[1] + ny) * lsb
        z = (-wz * d * (1.0 + sens[2]) + bias[2] + tco[2] * dtemp + rw[2] + nz) * lsb
        self._gyr_raw = (max(-32768, min(32767, round(x))), max(-32768, min(32767, round(y))),
                         max(-32768, min(32767, round(z))))    # chip Y, Z inverted on the board

    def _gen_accel(self, k: int, tk: float) -> None:
        part = self._part_params()
        e = self.errors
        rng = self._rng
        assert rng is not None
        self._acc_k = k
        _, (ax, ay, az) = self._truth(tk)
        chip = (ax / G, -ay / G, -az / G)
        lsb = 16384.0 / (1 << (self.regs.values[0x41] & 0x03))
        raw = []
        for i in range(3):
            v = chip[i] + part["acc_off"][i]
            if e.acc_noise_g:
                v += rng.gauss(0.0, e.acc_noise_g)
            raw.append(max(-32768, min(32767, round(v * lsb))))
        self._acc_raw = (raw[0], raw[1], raw[2])
