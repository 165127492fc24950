"""BoardPowerLib: the peripheral power rail (GPIO43), USB detect (GPIO1) and battery ADC (GPIO3).

Battery volts = raw / 4095 * 3.3 V * 2 + 0.18 V (BoardPowerLib.h:44-48). The rail's cached flag
is shared without a lock between loopTask, every command setter and the motion task (H18), so it
is instrumented. The hardware behind the pins (what the rail powers, what the ADC reads) is the
assembly's: this code only drives and reads pins.
"""

from __future__ import annotations

from emu.arduino import HIGH, INPUT, LOW, OUTPUT, analogRead, digitalRead, digitalWrite, pinMode
from emu.shared import shared_field
from services.config.robot_config import BOARD_POWER, ROBOT_CONFIG


class BoardPowerLib:
    """Rail enable, USB presence and battery voltage of the XIAO board."""

    system_enabled_ = shared_field(False)

    def __init__(self, enable_pin: int = ROBOT_CONFIG.pins.sys_enable,
                 usb_pin: int = ROBOT_CONFIG.pins.usb_detect,
                 bat_pin: int = ROBOT_CONFIG.pins.bat_adc) -> None:
        self.enable_pin = enable_pin
        self.usb_pin = usb_pin
        self.bat_pin = bat_pin

    def begin(self) -> None:
        """Enable pin as an output driven high (rail on), USB detect as an input."""
        pinMode(self.enable_pin, OUTPUT)
        digitalWrite(self.enable_pin, HIGH)
        self.system_enabled_ = True
        pinMode(self.usb_pin, INPUT)

    def set_system_enabled(self, on: bool) -> None:
        """Switch the peripheral rail and remember it."""
        digitalWrite(self.enable_pin, HIGH if on else LOW)
        self.system_enabled_ = bool(on)

    def system_enabled(self) -> bool:
        """The cached rail state."""
        return bool(self.system_enabled_)

    def usb_present(self) -> bool:
        """USB power present (detect pin high)."""
        return digitalRead(self.usb_pin) == HIGH

    def read_battery_raw(self) -> int:
        """One 12-bit ADC reading of the divider."""
        return analogRead(self.bat_pin)

    def battery_volts(self) -> float:
        """Battery voltage from one ADC reading."""
        raw = self.read_battery_raw()
        b = BOARD_POWER
        return raw / b.adc_full_scale * b.vref_v * b.divider + b.offset_v
