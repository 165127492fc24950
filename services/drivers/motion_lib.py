"""MotionLib: four TB6612-style motors on PCA9685 channels and the holonomic drive mix.

svc-motion-odom.md section 3 (MotionLib.cpp/.h): begin = driver begin (result ignored),
set_pwm_freq(freq), totem-pole outputs, stop all; motor_set writes IN1, IN2, PWM in that order
(three transactions); duty N = lroundf(4095 s) with 0 -> full OFF, 4095 -> full ON; drive mix
BR = +L+T+R, FR = -L+T-R, BL = +L-T-R, FL = -L-T+R scaled so the largest is at most 1, with
|d| < 0.02 coasting. The caller holds the I2C mutex.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from emu.arduino import Wire
from services.drivers.pwm_servo_driver import Adafruit_PWMServoDriver
from services.util.c_float import constrain, lroundf

MOTOR_BR, MOTOR_FR, MOTOR_BL, MOTOR_FL = 0, 1, 2, 3
COAST_EPS = 0.02


@dataclass
class MotorPins:
    """PCA9685 channels of one motor."""

    pwm: int
    in1: int
    in2: int


def _default_motors() -> list[MotorPins]:
    return [MotorPins(7, 5, 6), MotorPins(1, 4, 2), MotorPins(8, 12, 9), MotorPins(15, 13, 14)]


@dataclass
class MotionConfig:
    """MotionLib::Config (library defaults; MotionService sets maxDuty01 = 1.0, 950 Hz)."""

    i2cAddr: int = 0x40
    pwmFreqHz: float = 1000.0
    maxDuty01: float = 0.5
    logicActiveLow: bool = False
    motors: list[MotorPins] = field(default_factory=_default_motors)
    polarity: list[int] = field(default_factory=lambda: [1, 1, 1, 1])


class MotionLib:
    """The firmware's motor layer."""

    def __init__(self, cfg: MotionConfig | None = None, wire: Any = Wire) -> None:
        self.cfg = cfg if cfg is not None else MotionConfig()
        self.pwm = Adafruit_PWMServoDriver(self.cfg.i2cAddr, wire)

    def begin(self) -> bool:
        """Driver begin (ignored), frequency, totem pole, all motors coast. Always true."""
        self.pwm.begin()
        self.pwm.set_pwm_freq(self.cfg.pwmFreqHz)
        self.pwm.set_output_mode(True)
        self.motors_stop_all()
        return True

    def _logic(self, ch: int, high: bool) -> None:
        level = high != self.cfg.logicActiveLow
        self.pwm.set_pin(ch, 4095 if level else 0)

    def _duty(self, ch: int, s01: float) -> None:
        self.pwm.set_pin(ch, lroundf(4095.0 * constrain(s01, 0.0, 1.0)))

    def motor_set(self, i: int, dir: int, speed01: float) -> None:
        """IN1, IN2, PWM for motor i: dir > 0 forward, < 0 reverse, 0 coast."""
        m = self.cfg.motors[i]
        s = constrain(speed01, 0.0, self.cfg.maxDuty01)
        d = dir * self.cfg.polarity[i]
        if d > 0:
            self._logic(m.in1, True)
            self._logic(m.in2, False)
            self._duty(m.pwm, s)
        elif d < 0:
            self._logic(m.in1, False)
            self._logic(m.in2, True)
            self._duty(m.pwm, s)
        else:
            self._logic(m.in1, False)
            self._logic(m.in2, False)
            self._duty(m.pwm, 0.0)

    def motor_brake(self, i: int) -> None:
        """IN1 = IN2 = high, PWM full on (short brake; unused by the services)."""
        m = self.cfg.motors[i]
        self._logic(m.in1, True)
        self._logic(m.in2, True)
        self._duty(m.pwm, 1.0)

    def motors_stop_all(self) -> None:
        """Coast all four motors (12 transactions)."""
        for i in range(4):
            self.motor_set(i, 0, 0.0)

    def drive(self, longitudinal: float, lateral: float, rotational: float,
              cap01: float = 1.0) -> None:
        """Holonomic mix of (L forward, T right, R CCW) into the four motors."""
        L = constrain(longitudinal, -1.0, 1.0)
        T = constrain(lateral, -1.0, 1.0)
        R = constrain(rotational, -1.0, 1.0)
        d = (L + T + R, -L + T - R, L - T - R, -L - T + R)
        m = max(1.0, max(abs(x) for x in d))
        k = min(constrain(cap01, 0.0, 1.0), self.cfg.maxDuty01) / m
        for i in range(4):
            if abs(d[i]) < COAST_EPS:
                self.motor_set(i, 0, 0.0)
            else:
                self.motor_set(i, 1 if d[i] >= 0 else -1, abs(d[i]) * k)
