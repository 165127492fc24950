"""BoardPowerLib: the peripheral power rail (GPIO43), USB detect (GPIO1) and battery ADC (GPIO3).

Battery volts = raw / 4095 * 3.3 V * 2 + 0.18 V (BoardPowerLib.h:44-48). The rail's cached flag
is shared without a lock between loopTask, every command setter and the motion task (H18), so it
is instrumented. The hardware behind the pins (what the rail powers, what the ADC reads) is the
assembly's: this code only drives and reads pins.

Fix h18 (``h18=True``): the flag and the pin are switched and read inside a critical section
(``mux_``), and a setter claims the rail with `claim_rail` (count the claim, switch on if off,
in one section) while loop switches it off only with `release_if_unclaimed`, which does nothing
if any claim came after loop started deciding. Loop's decision reads state behind other locks
(motion's cmdMux_, fix h17's actuator mutex), so it cannot itself sit inside this section (a
mutex taken in a spinlock) or under a power mutex (power -> actuator in loop, actuator -> power
in the setters: a lock-order inversion); the claim count makes decide-and-switch atomic against
every claim without nesting any lock.
"""

from __future__ import annotations

from emu.arduino import HIGH, INPUT, LOW, OUTPUT, analogRead, digitalRead, digitalWrite, pinMode
from emu.freertos import portENTER_CRITICAL, portEXIT_CRITICAL, portMUX_TYPE
from emu.kernel import running_kernel
from emu.shared import shared_field
from services.config.robot_config import BOARD_POWER, ROBOT_CONFIG


class BoardPowerLib:
    """Rail enable, USB presence and battery voltage of the XIAO board."""

    system_enabled_ = shared_field(False)
    claims_ = shared_field(0, name="BoardPowerLib.claims_")  # fix h18: rail claims so far

    def __init__(self, enable_pin: int = ROBOT_CONFIG.pins.sys_enable,
                 usb_pin: int = ROBOT_CONFIG.pins.usb_detect,
                 bat_pin: int = ROBOT_CONFIG.pins.bat_adc, h18: bool = False) -> None:
        self.enable_pin = enable_pin
        self.usb_pin = usb_pin
        self.bat_pin = bat_pin
        self.h18 = h18
        self.mux_ = portMUX_TYPE("BoardPowerLib.mux_ (fix h18)") if h18 else None

    def _enter(self) -> None:
        if self.mux_ is not None:
            portENTER_CRITICAL(self.mux_)

    def _exit(self) -> None:
        if self.mux_ is not None:
            portEXIT_CRITICAL(self.mux_)

    def begin(self) -> None:
        """Enable pin as an output driven high (rail on), USB detect as an input."""
        pinMode(self.enable_pin, OUTPUT)
        self._enter()
        digitalWrite(self.enable_pin, HIGH)
        self.system_enabled_ = True
        self._exit()
        pinMode(self.usb_pin, INPUT)

    def set_system_enabled(self, on: bool) -> None:
        """Switch the peripheral rail and remember it."""
        self._enter()
        digitalWrite(self.enable_pin, HIGH if on else LOW)
        self.system_enabled_ = bool(on)
        self._exit()

    def system_enabled(self) -> bool:
        """The cached rail state (outside a run, e.g. a test's check: no section)."""
        if self.mux_ is None or running_kernel() is None:
            return bool(self.system_enabled_)
        self._enter()
        on = bool(self.system_enabled_)
        self._exit()
        return on

    # ---- fix h18: claims and the conditional switch-off -----------------------------------
    def claim_rail(self) -> bool:
        """Fix h18: a setter wants the rail: count the claim and switch the rail on if it is
        off, in one section; True if this call switched it on (the caller settles/re-inits)."""
        self._enter()
        self.claims_ = self.claims_ + 1
        was_on = bool(self.system_enabled_)
        if not was_on:
            digitalWrite(self.enable_pin, HIGH)
            self.system_enabled_ = True
        self._exit()
        return not was_on

    def claims(self) -> int:
        """Fix h18: the claim count, read before loop starts deciding."""
        self._enter()
        n = self.claims_
        self._exit()
        return n

    def release_if_unclaimed(self, seen: int) -> bool:
        """Fix h18: loop's switch-off, done only if no setter claimed the rail since loop read
        ``seen`` (a claim meanwhile means a fresh command loop's decision did not see)."""
        self._enter()
        off = self.claims_ == seen and bool(self.system_enabled_)
        if off:
            digitalWrite(self.enable_pin, LOW)
            self.system_enabled_ = False
        self._exit()
        return off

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
