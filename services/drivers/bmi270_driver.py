"""BMI270Driver: init under the I2C lock, boot bias calibration, and the yaw integrator.

svc-motion-odom.md section 1 (firmware main/lib/drivers/BMI270Driver.cpp), defects included:
a rejected gyro spike returns true without writing the output (the caller publishes its
pre-initialised 0), a gap > 50 ms is not integrated, rotations below ~0.83 dps vanish in the
bias estimator's dead zone, the range/NaN guard on gx, gy and gz can never fire.
"""

from __future__ import annotations

import math
from typing import Any

from emu.arduino import Serial, Wire, delay, micros
from services.drivers.sparkfun_bmi270 import BMI270
from services.util.c_printf import serial_printf

BMI270_ADDR = 0x68
REG_PWR_CONF = 0x7C
REG_PWR_CTRL = 0x7D
PWR_CTRL_ACC_GYR_TEMP = 0x0E
LOCK_INIT_MS = 5000
LOCK_READ_MS = 60
LOCK_REG_MS = 100
BOOT_CAL_N = 300
RECAL_N = 200
CAL_SPACING_MS = 4
CAL_MOTION_GATE_DPS = 2.0
SPIKE_DPS = 50.0
MAX_DT_S = 0.05
IIR_A = 0.70
TIER1_DPS, TIER2_DPS = 0.25, 0.60
GAIN1, GAIN2 = 1.0 / 6000.0, 1.0 / 12000.0
GYRO_MAX_DPS = 2000.0


def _set_out(ref: Any, value: float) -> None:
    if isinstance(ref, list):
        ref[0] = value
    else:
        ref.value = value


class BMI270Driver:
    """The firmware's BMI270 wrapper (one per robot, used by OdomService)."""

    def __init__(self, addr: int = BMI270_ADDR, lock: Any = None, wire: Any = Wire) -> None:
        self.addr = addr
        self.lock = lock                  # I2C_LOCK/I2C_UNLOCK helpers (None: no locking)
        self.wire = wire
        self.imu = BMI270()
        self.started = False
        self.invert = False
        self.offset_deg = 0.0
        self.bias_z = 0.0
        self.filt = 0.0
        self.yaw_int = 0.0
        self.prev_gz = 0.0
        self.prev_valid = False
        self.last_us = 0
        self.gx = self.gy = self.gz = 0.0
        self.ax = self.ay = 0.0
        self.max_dt_s = MAX_DT_S          # gap guard (a fix option may widen it)

    # ---- locking ----------------------------------------------------------------------------
    def _lock(self, ms: int) -> bool:
        return True if self.lock is None else self.lock.lock(ms)

    def _unlock(self) -> None:
        if self.lock is not None:
            self.lock.unlock()

    # ---- init -------------------------------------------------------------------------------
    def begin(self) -> bool:
        """Library init (5 s lock), PWR_CTRL = 0x0E, 2 ms, 300-sample bias calibration."""
        if not self._lock(LOCK_INIT_MS):
            Serial.println("[BMI270] beginI2C lock timeout")
            return False
        rc = self.imu.begin_i2c(self.addr, self.wire)
        self._unlock()
        if rc != 0:
            serial_printf("[BMI270] beginI2C failed rc=%d addr=0x%02X\n", rc, self.addr)
            return False
        self.write_reg(REG_PWR_CTRL, PWR_CTRL_ACC_GYR_TEMP)      # result ignored
        delay(2)
        s = 0.0
        good = 0
        for _ in range(BOOT_CAL_N):
            if self.read_sensor() and abs(self.gz) < CAL_MOTION_GATE_DPS:
                s += self.gz
                good += 1
            delay(CAL_SPACING_MS)
        if good >= BOOT_CAL_N // 4:
            self.bias_z = s / good
        else:
            Serial.println("[BMI270] WARN: motion during calibration, bias unchanged")
        self.filt = 0.0
        self.yaw_int = 0.0
        self.last_us = micros()
        self.started = True
        serial_printf("[BMI270] init OK addr=0x%02X biasZ=%.5f dps\n", self.addr, self.bias_z)
        return True

    def sleep(self) -> bool:
        """PWR_CONF 0x00, 1 ms, PWR_CTRL 0x00, 2 ms, PWR_CONF 0x02, 1 ms; true if not started."""
        if not self.started:
            return True
        ok = self.write_reg(REG_PWR_CONF, 0x00)
        delay(1)
        ok = self.write_reg(REG_PWR_CTRL, 0x00) and ok
        delay(2)
        ok = self.write_reg(REG_PWR_CONF, 0x02) and ok
        delay(1)
        if ok:
            self.started = False
            Serial.println("[BMI270] sleep OK")
        else:
            Serial.println("[BMI270] sleep FAILED")
        return ok

    def recalibrate_bias(self) -> bool:
        """200 raw samples 4 ms apart; needs 50 with |gz| < 2 dps; false if not started."""
        if not self.started:
            return False
        s = 0.0
        good = 0
        for _ in range(RECAL_N):
            if self.read_sensor() and abs(self.gz) < CAL_MOTION_GATE_DPS:
                s += self.gz
                good += 1
            delay(CAL_SPACING_MS)
        if good < RECAL_N // 4:
            return False
        self.bias_z = s / good
        self.filt = 0.0
        self.prev_valid = False
        serial_printf("[BMI270] bias recal: %.5f dps (n=%d)\n", self.bias_z, good)
        return True

    # ---- samples ----------------------------------------------------------------------------
    def read_sensor(self) -> bool:
        """One sample under a 60 ms lock (burst + 450 us wait inside it)."""
        if not self._lock(LOCK_READ_MS):
            return False
        rc = self.imu.get_sensor_data()
        self._unlock()
        if rc != 0:
            return False
        d = self.imu.data
        self.gx, self.gy, self.gz = d.gyroX, d.gyroY, d.gyroZ
        self.ax, self.ay = d.accelX, d.accelY
        gx, gy, gz = self.gx, self.gy, self.gz
        if not (math.isfinite(gx) and math.isfinite(gy) and math.isfinite(gz)):
            return False
        return abs(gx) <= GYRO_MAX_DPS and abs(gy) <= GYRO_MAX_DPS and abs(gz) <= GYRO_MAX_DPS

    def read_yaw_deg(self, out: Any) -> bool:
        """Integrate gz into yaw degrees in [0, 360); writes out[0] (or out.value) on success."""
        if not self.started:
            return False
        if not self.read_sensor():
            return False
        gz = self.gz
        if self.prev_valid and abs(gz - self.prev_gz) > SPIKE_DPS:
            self.prev_gz = gz
            return True                               # [defect] output not written
        self.prev_gz = gz
        self.prev_valid = True
        now = micros()
        dt = (now - self.last_us) * 1e-6
        self.last_us = now
        if dt <= 0.0 or dt > self.max_dt_s:
            _set_out(out, self._yaw_out())
            return True
        gc = gz - self.bias_z
        self.filt = IIR_A * self.filt + (1.0 - IIR_A) * gc
        if abs(self.filt) < TIER1_DPS:
            self.bias_z += gc * GAIN1
            self.filt = 0.0
        elif abs(self.filt) < TIER2_DPS:
            self.bias_z += gc * GAIN2
        self.yaw_int += self.filt * dt
        _set_out(out, self._yaw_out())
        return True

    def _yaw_out(self) -> float:
        y = (-self.yaw_int if self.invert else self.yaw_int) + self.offset_deg
        while y >= 360.0:
            y -= 360.0
        while y < 0.0:
            y += 360.0
        return y

    # ---- raw registers ------------------------------------------------------------------------
    def write_reg(self, reg: int, val: int) -> bool:
        """One register write under its own 100 ms lock."""
        if not self._lock(LOCK_REG_MS):
            return False
        w = self.wire
        w.beginTransmission(self.addr)
        w.write(reg)
        w.write(val)
        ok = w.endTransmission() == 0
        self._unlock()
        return ok

    def read_reg(self, reg: int, out: Any) -> bool:
        """Repeated-start register read (present in the firmware, never called)."""
        if not self._lock(LOCK_REG_MS):
            return False
        w = self.wire
        w.beginTransmission(self.addr)
        w.write(reg)
        ok = w.endTransmission(False) == 0 and w.requestFrom(self.addr, 1) == 1
        if ok:
            _set_out(out, w.read())
        self._unlock()
        return ok

    # ---- accessors ----------------------------------------------------------------------------
    def set_invert(self, inv: bool) -> None:
        """Yaw inversion (OdomService sets true: yaw = -integral of gz)."""
        self.invert = inv

    def set_offset_deg(self, deg: float) -> None:
        """Offset added to the integrated yaw."""
        self.offset_deg = deg

    def get_offset_deg(self) -> float:
        """Current yaw offset in degrees."""
        return self.offset_deg

    def get_bias_dps(self) -> float:
        """Gyro z bias estimate."""
        return self.bias_z

    def get_filt_dps(self) -> float:
        """Filtered, bias-corrected rate."""
        return self.filt

    def get_accel_horiz_mag_g(self) -> float:
        """sqrt(ax^2 + ay^2) of the last sample, in g."""
        return math.hypot(self.ax, self.ay)
