"""ActuatorService: the two servos, the buzzer and the RGB LED behind one service (svc-vision.md 9).

Setters run in whatever task calls them (loopTask: battery LED, MIDI; async_tcp: WebSocket
text; chime: cues) and share the remembered state and the hardware with no lock (H17): the
state is instrumented. With auto peripheral power on, a servo or buzzer action switches the
rail on if it is off and sleeps `peripheral_power_on_settle_ms` in the calling task. It does not
ask motion to re-initialise the PCA9685 (only the loop's gating and motion commands do), so a
rail it switched on leaves the PCA9685 in its power-on sleep and the motors dead until the next
power cycle (H25: a chime on a client's connect after the rail idled off, when the chime task
runs before loop's gating; fix h25 passes `on_rail_on`, motion's signalPowerRestored). Every
servo, buzzer and LED call but `buzzer_off` records "last use". Fix h17 runs every operation
under one recursive actuator mutex (state and hardware updated together; it does not stop the
chime's closing buzzer-off from ending a MIDI note, which is ordering, not a data race). Fix
h18 marks the use before the rail check and claims the rail through BoardPowerLib.claim_rail, so
loop's gating cannot switch the rail off during the settle (H18). The LED lock (taken by the
chime) and the WebSocket LED gate are flags the main loop's USB battery pulse reads.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import wraps
from typing import Any, TypeVar

from emu.arduino import delay, millis
from emu.freertos import (
    portMAX_DELAY,
    vQueueAddToRegistry,
    xSemaphoreCreateRecursiveMutex,
    xSemaphoreGiveRecursive,
    xSemaphoreTakeRecursive,
)
from emu.shared import shared_field
from services.board_power_lib import BoardPowerLib
from services.drivers.buzzer_lib import BuzzerLib
from services.drivers.rgb_led_lib import RgbLedLib
from services.drivers.servo_lib import ServoLib
from services.net.ws_text import TextSettings, parse_settings
from services.util.c_float import to_int32

BEGIN_SERVO_DEG = 90
WS_BUZZER_DUTY = 0.5


F = TypeVar("F", bound=Callable[..., Any])


def _locked(fn: F) -> F:
    """Fix h17: the operation under the actuator mutex (no lock in the faithful build)."""
    @wraps(fn)
    def run(self: ActuatorService, *args: Any, **kw: Any) -> Any:
        m = self.lock_
        if m is None:
            return fn(self, *args, **kw)
        xSemaphoreTakeRecursive(m, portMAX_DELAY)
        try:
            return fn(self, *args, **kw)
        finally:
            xSemaphoreGiveRecursive(m)
    return run  # type: ignore[return-value]


def _clamp_u8(v: int) -> int:
    return 0 if v < 0 else 255 if v > 255 else int(v)


class ActuatorService:
    """Servos, buzzer and LED with the rail auto-power and the LED lock/gate."""

    servo1_deg_ = shared_field(BEGIN_SERVO_DEG, name="ActuatorService.servo1Deg_")
    servo2_deg_ = shared_field(BEGIN_SERVO_DEG, name="ActuatorService.servo2Deg_")
    buzzer_hz_ = shared_field(0, name="ActuatorService.buzzerHz_")
    r_ = shared_field(0, name="ActuatorService.r_")
    g_ = shared_field(0, name="ActuatorService.g_")
    b_ = shared_field(0, name="ActuatorService.b_")
    ws_led_enabled_ = shared_field(False, name="ActuatorService.wsLedEnabled_")
    led_lock_until_ms_ = shared_field(0, name="ActuatorService.ledLockUntilMs_")
    last_use_ms_ = shared_field(0, name="ActuatorService.lastUseMs_")

    def __init__(self, servos: ServoLib | None = None, buzzer: BuzzerLib | None = None,
                 rgb: RgbLedLib | None = None, h17: bool = False, h18: bool = False) -> None:
        self.servos = servos or ServoLib()
        self.buzzer = buzzer or BuzzerLib()
        self.rgb = rgb or RgbLedLib()
        self.power: BoardPowerLib | None = None
        self.auto_power = True
        self.idle_timeout_ms = 1200
        self.settle_ms = 12
        self.on_rail_on: Callable[[], None] | None = None  # fix h25
        self.h17 = h17
        self.h18 = h18  # fix h18: mark the use, then BoardPowerLib.claim_rail
        self.lock_: Any = None  # fix h17: the actuator mutex, created by begin()

    # ---- start-up -------------------------------------------------------------------------
    def configure_auto_power(self, enabled: bool, idle_timeout_ms: int, settle_ms: int,
                             power: BoardPowerLib | None,
                             on_rail_on: Callable[[], None] | None = None) -> None:
        """Copy the auto-power settings (main.cpp:610: once, at boot); ``on_rail_on`` (fix
        h25) is called after this service switched the rail on."""
        self.auto_power = bool(enabled)
        self.idle_timeout_ms = int(idle_timeout_ms)
        self.settle_ms = int(settle_ms)
        self.power = power
        self.on_rail_on = on_rail_on

    def begin(self) -> None:
        """Servos attached and at 90 degrees, buzzer attached and silent, LED cleared."""
        if self.h17 and self.lock_ is None:
            self.lock_ = xSemaphoreCreateRecursiveMutex()
            vQueueAddToRegistry(self.lock_, "ActuatorService.mutex (fix h17)")
        self.servos.begin()
        self.buzzer.begin()
        self.rgb.begin()
        self.set_servo1_deg(BEGIN_SERVO_DEG)
        self.set_servo2_deg(BEGIN_SERVO_DEG)
        self.buzzer_off()
        self.led_off()

    # ---- power ----------------------------------------------------------------------------
    def _ensure_power(self) -> None:
        p = self.power
        if self.h18 and self.auto_power and p is not None:
            # fix h18: note the use first, then claim the rail (check-and-switch in one step
            # with loop's decide-and-switch), so loop never finds it unwanted while we settle
            self._mark_use()
            switched = p.claim_rail()
        elif self.auto_power and p is not None and not p.system_enabled():
            p.set_system_enabled(True)  # [H18] the use is marked after the settle: loop sees
            switched = True  # the rail unwanted meanwhile and may switch it off
        else:
            switched = False
        if switched:
            delay(self.settle_ms)
            if self.on_rail_on is not None:
                self.on_rail_on()

    def _mark_use(self) -> None:
        self.last_use_ms_ = millis()

    @_locked
    def wants_peripheral_power(self, now_ms: int) -> bool:
        """Auto-power off, the buzzer sounding, or a use younger than the idle timeout."""
        return (not self.auto_power or self.buzzer_hz_ != 0
                or now_ms - self.last_use_ms_ < self.idle_timeout_ms)

    # ---- operations -----------------------------------------------------------------------
    @_locked
    def _servo(self, index: int, deg: float) -> None:
        self._ensure_power()
        self._mark_use()
        whole = self.servos.set_deg(index, deg)
        if index == 1:
            self.servo1_deg_ = whole
        else:
            self.servo2_deg_ = whole

    def set_servo1_deg(self, deg: float) -> None:
        """Servo 1 (GPIO9) to ``deg``, clamped 0..180, whole degrees."""
        self._servo(1, deg)

    def set_servo2_deg(self, deg: float) -> None:
        """Servo 2 (GPIO8) to ``deg``."""
        self._servo(2, deg)

    @_locked
    def set_buzzer_tone(self, freq_hz: int, duty01: float = WS_BUZZER_DUTY) -> None:
        """Sound ``freq_hz`` (a frequency the LEDC rejects silences the buzzer instead)."""
        self._ensure_power()
        self._mark_use()
        self.buzzer_hz_ = int(freq_hz)
        self.buzzer.tone(int(freq_hz), duty01)

    @_locked
    def buzzer_off(self) -> None:
        """Silence (does not count as a use)."""
        self.buzzer_hz_ = 0
        self.buzzer.off()

    @_locked
    def set_led(self, r: int, g: int, b: int) -> None:
        """Show (r, g, b) and remember it."""
        self._mark_use()
        self.r_ = r
        self.g_ = g
        self.b_ = b
        self.rgb.set(r, g, b)

    def led_off(self) -> None:
        """LED black."""
        self.set_led(0, 0, 0)

    @_locked
    def all_off(self) -> None:
        """Buzzer off, LED off, both servos detached (the sleep paths)."""
        self.buzzer_off()
        self.led_off()
        self.servos.detach_all()

    @_locked
    def led_rgb(self) -> tuple[int, int, int]:
        """The remembered colour (three separate loads: a concurrent writer can tear it)."""
        return self.r_, self.g_, self.b_

    # ---- LED lock and WebSocket gate ------------------------------------------------------
    @_locked
    def lock_led(self, ms: int) -> None:
        """Keep the battery pulse off the LED until now + ``ms`` (absolute: not wrap-safe)."""
        self.led_lock_until_ms_ = (millis() + int(ms)) & 0xFFFFFFFF

    @_locked
    def is_led_locked(self, now_ms: int | None = None) -> bool:
        """now < locked-until, compared as absolute times (ActuatorService.h:33-34, H17)."""
        now = millis() if now_ms is None else now_ms
        return (now & 0xFFFFFFFF) < self.led_lock_until_ms_

    @_locked
    def set_ws_led_enabled(self, on: bool) -> None:
        """Open or close the gate for WebSocket LED commands."""
        self.ws_led_enabled_ = bool(on)

    @_locked
    def ws_led_enabled(self) -> bool:
        """Whether WebSocket LED commands act."""
        return bool(self.ws_led_enabled_)

    # ---- WebSocket JSON (ActuatorService.cpp:133-170) ---------------------------------------
    @_locked
    def apply_ws_settings(self, s: TextSettings) -> bool:
        """servo1, servo2, buzzer, then r+g+b (gated), all that are present; whether any was."""
        handled = False
        if s.servo1 is not None:
            self.set_servo1_deg(s.servo1)
            handled = True
        if s.servo2 is not None:
            self.set_servo2_deg(s.servo2)
            handled = True
        if s.buzzer is not None:
            hz = to_int32(s.buzzer)
            if hz <= 0:
                self.buzzer_off()
            else:
                self.set_buzzer_tone(hz, WS_BUZZER_DUTY)
            handled = True
        if s.led is not None:
            if self.ws_led_enabled():
                self.set_led(*(_clamp_u8(v) for v in s.led))
            handled = True
        return handled

    def handle_ws_text(self, msg: str) -> bool:
        """handleWsText: the actuator keys of a text message, applied in the firmware's order."""
        return self.apply_ws_settings(parse_settings(msg))

    def state(self) -> dict[str, Any]:
        """Emulator view of the remembered state (not firmware output)."""
        return {"servo1_deg": self.servo1_deg_, "servo2_deg": self.servo2_deg_,
                "buzzer_hz": self.buzzer_hz_, "led": self.led_rgb(),
                "ws_led_enabled": self.ws_led_enabled()}


__all__ = ["ActuatorService"]
