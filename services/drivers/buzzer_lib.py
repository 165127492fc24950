"""BuzzerLib.h: the passive buzzer on GPIO7, LEDC PWM with 10-bit duty (svc-vision.md 9.1).

`begin` attaches the pin at 2000 Hz and silences it. `tone(freq, duty01)` sets the frequency,
then the duty to duty01 * 1023 (float, truncated); a frequency the LEDC rejects (ledcChangeFrequency
returns 0, e.g. 0 Hz or below what a 10-bit timer can divide down to) turns the buzzer off
instead. `off` writes duty 0 (the timer keeps its frequency).
"""

from __future__ import annotations

from emu.esp32_hal_ledc import ledcAttach, ledcChangeFrequency, ledcWrite
from services.config.c_numbers import f32
from services.config.robot_config import ROBOT_CONFIG
from services.util.c_float import to_uint32

BUZZER_RES_BITS = 10
BUZZER_INIT_HZ = 2000
DUTY_MAX = (1 << BUZZER_RES_BITS) - 1  # 1023


class BuzzerLib:
    """LEDC tone / off on one pin."""

    def __init__(self, pin: int = ROBOT_CONFIG.pins.buzzer_pwm) -> None:
        self.pin = pin
        self.attached = False

    def begin(self) -> bool:
        """Attach at 2000 Hz, 10 bits, silent."""
        self.attached = ledcAttach(self.pin, BUZZER_INIT_HZ, BUZZER_RES_BITS)
        self.off()
        return self.attached

    def tone(self, freq_hz: int, duty01: float = 0.5) -> bool:
        """Sound ``freq_hz`` at ``duty01``; off (False) if the LEDC rejects the frequency."""
        if ledcChangeFrequency(self.pin, int(freq_hz), BUZZER_RES_BITS) == 0:
            self.off()
            return False
        ledcWrite(self.pin, to_uint32(f32(f32(duty01) * DUTY_MAX)))
        return True

    def off(self) -> None:
        """Duty 0."""
        ledcWrite(self.pin, 0)


__all__ = ["BUZZER_INIT_HZ", "BUZZER_RES_BITS", "BuzzerLib"]
