"""ServoLib.h: the two hobby servos (ESP32Servo), servo 1 on GPIO9, servo 2 on GPIO8.

Pulse range 500-2500 us over 0-180 degrees (svc-vision.md section 9.1); an angle is clamped to
0..180 and truncated to whole degrees before it reaches the library (a NaN becomes INT32_MAX,
as the float-to-int conversion does, and so the 2500 us end).
"""

from __future__ import annotations

from services.config.robot_config import ROBOT_CONFIG
from services.drivers.esp32_servo import Servo
from services.util.c_float import constrain, to_int32

SERVO_MIN_US = 500
SERVO_MAX_US = 2500


class ServoLib:
    """Servo 1 and servo 2."""

    def __init__(self, pin1: int = ROBOT_CONFIG.pins.servo1_pwm,
                 pin2: int = ROBOT_CONFIG.pins.servo2_pwm) -> None:
        self.pins = (pin1, pin2)
        self.servos = (Servo(), Servo())

    def begin(self) -> None:
        """Attach both servos with the 500-2500 us range."""
        for s, pin in zip(self.servos, self.pins, strict=True):
            s.attach(pin, SERVO_MIN_US, SERVO_MAX_US)

    def set_deg(self, index: int, deg: float) -> int:
        """Drive servo ``index`` (1 or 2) to ``deg``; the whole degrees written."""
        whole = to_int32(constrain(float(deg), 0.0, 180.0))
        self.servos[index - 1].write(whole)  # a detached servo ignores it
        return whole

    def detach_all(self) -> None:
        """Both servos off (no pulses)."""
        for s in self.servos:
            s.detach()


__all__ = ["SERVO_MAX_US", "SERVO_MIN_US", "ServoLib"]
