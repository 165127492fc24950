"""MotionService: drive commands -> field-centric rotation, heading hold, slew -> MotionLib PWM.

svc-motion-odom.md section 2 (MotionService.cpp:30-271): task "motion", 10 KiB PSRAM stack,
priority 3, core 1. PCA9685 begin under g_i2cMutex with no timeout; deadband, Kp, Kd and the wait
period latched once; then each pass waits ulTaskNotifyTake(clear, 1000/control_rate_hz = 20 ms),
so it runs once per command notification and at least every 20 ms, and writes the PCA9685 under
a 50 ms bus lock (skipping the write on a timeout: H3). The command vector is three volatile
floats (H5), its last-non-zero time and the re-init flag are volatile too: all instrumented.
Fix options: h3 (roll back and retry on a lock timeout; keep the re-init flag until done),
h4 (command deadman at teleop_timeout_ms), h5 (command vector as one struct under a spinlock),
h18 (a non-zero command claims the rail: BoardPowerLib.claim_rail), h20 (the sleep branch reports
idle only once its stop ran under the bus lock).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

from emu.arduino import millis
from emu.freertos import (
    pdMS_TO_TICKS,
    pdTRUE,
    portENTER_CRITICAL,
    portEXIT_CRITICAL,
    portMUX_TYPE,
    ulTaskNotifyTake,
    vTaskDelay,
    xTaskNotifyGive,
)
from emu.kernel import current_kernel
from emu.shared import SharedStruct, shared_field
from services.config.app_config import (
    MotionRuntimeConfig,
    consumer_deadband,
    consumer_motion_wait_ms,
    consumer_slew_step,
    consumer_speed_limit,
)
from services.config.c_numbers import f32
from services.config.robot_config import HEADING_HOLD, PCA9685
from services.core.bus_locks import I2C_LOCK, I2C_UNLOCK
from services.core.drive_defs import drive_vector
from services.costs import cost
from services.drivers.motion_lib import MotionConfig, MotionLib
from services.fixes import FAITHFUL, FirmwareFixes
from services.util.task_util import STACK_KB, CreateTaskPSRAM
from services.util.volatile import volatile_field

TASK_NAME = "motion"
TASK_STACK = STACK_KB(10)
TASK_PRIO = 3
TASK_CORE = 1
LOCK_OUTPUT_MS = 50
LOCK_REINIT_MS = 100
LOCK_SLEEP_MS = 100
SLEEP_POLL_MS = 10
NONZERO_TELEOP = 0.001
NONZERO_POWER = 0.01
RESPONSE_INIT = 120.0
RESP_SCALE_MIN, RESP_SCALE_MAX = 0.65, 1.20
RESPONSE_EMA = 0.10
RESPONSE_UPDATE_MIN = 0.03
RESPONSE_DEN_GUARD = 0.05
ROT_CORR_EMA = 0.18
YAW_RATE_KEEP = 0.85
SPEED_SCALE_SLOPE = 0.35
DT_MIN_S, DT_MAX_S = 0.001, 0.10


def _clamp(v: float, lo: float, hi: float) -> float:
    """C clamp: NaN passes through (both comparisons are false)."""
    return lo if v < lo else hi if v > hi else v


def _wrap180(d: float) -> float:
    while d > 180.0:
        d -= 360.0
    while d < -180.0:
        d += 360.0
    return d


def _approach(cur: float, target: float, step: float) -> float:
    d = target - cur
    if d > step:
        return cur + step
    if d < -step:
        return cur - step
    return target


@dataclass
class MotionStats:
    """Test-side counters (not firmware state)."""

    iterations: int = 0
    writes: int = 0
    lock_timeouts: int = 0
    reinits: int = 0
    reinits_lost: int = 0
    deadman_stops: int = 0
    wake_ns: list[int] = field(default_factory=list)
    write_ns: list[int] = field(default_factory=list)
    timeout_ns: list[int] = field(default_factory=list)
    commands_seen: list[tuple[float, float, float]] = field(default_factory=list)


class MotionService:
    """The motion task and its command interface (MotionService.h)."""

    needs_reinit_ = shared_field(False, name="MotionService.needsReinit_")
    # volatile uint32 words (MotionService.h:45-60): nothing is handed off through them
    last_non_zero_cmd_ms_ = volatile_field(0, name="MotionService.lastNonZeroCommandMs_")
    last_cmd_rx_ms_ = volatile_field(0, name="MotionService.lastCommandRxMs_")  # fix h4
    sleep_requested_ = shared_field(False, name="MotionService.sleepRequested_")
    idle_ = shared_field(False, name="MotionService.idle_")

    def __init__(self, fixes: FirmwareFixes = FAITHFUL) -> None:
        self.fixes = fixes
        self.cmd_ = SharedStruct("MotionService.cmd_", longitudinal=0.0, lateral=0.0,
                                 rotational=0.0)
        self.cfg_ = SharedStruct("MotionService.cfg_", **asdict(MotionRuntimeConfig()))
        self.cmd_mux_ = portMUX_TYPE("MotionService.cmdMux_")
        self.lib = MotionLib(MotionConfig(i2cAddr=PCA9685.address, pwmFreqHz=PCA9685.pwm_hz,
                                          maxDuty01=PCA9685.max_duty))
        self.task: Any = None
        self.pose: Any = None
        self.power: Any = None
        self.auto_power = False
        self.idle_timeout_ms = 1200
        self.settle_ms = 12
        self.stats = MotionStats()
        self.record_commands = False

    # ---- configuration --------------------------------------------------------------------
    def configure(self, cfg: MotionRuntimeConfig) -> None:
        """Copy the motion config, field by field and without a lock (MotionService.h:16)."""
        self.cfg_.update(**asdict(cfg))

    def configure_auto_power(self, enabled: bool, idle_timeout_ms: int, settle_ms: int) -> None:
        """Auto peripheral power parameters (copied once in setup)."""
        self.auto_power = bool(enabled)
        self.idle_timeout_ms = int(idle_timeout_ms)
        self.settle_ms = int(settle_ms)

    def start(self, pose: Any, power: Any = None) -> bool:
        """Create the motion task (reads yaw from ``pose``, the rail flag from ``power``)."""
        self.pose = pose
        self.power = power
        out: list[Any] = [None]
        ok = CreateTaskPSRAM(self._task, TASK_NAME, TASK_STACK, None, TASK_PRIO, TASK_CORE, out)
        self.task = out[0]
        return ok

    # ---- command interface (any task) -----------------------------------------------------
    def set_command(self, dir: int, speed: float) -> None:
        """Discrete direction: mapped onto set_command_vec; dir > 6 changes nothing."""
        v = drive_vector(dir, speed)
        if v is not None:
            self.set_command_vec(*v)

    def set_command_vec(self, longitudinal: float, lateral: float, rotational: float) -> None:
        """Store the clamped vector, note non-zero time, auto-power the rail, notify motion."""
        cost("motion.set_command")
        lin = consumer_speed_limit(self.cfg_.max_linear_speed)
        rot = consumer_speed_limit(self.cfg_.max_rot_speed)
        L = f32(_clamp(longitudinal, -lin, lin))
        T = f32(_clamp(lateral, -lin, lin))
        R = f32(_clamp(rotational, -rot, rot))
        if self.fixes.h4:  # the deadman's receive time goes with the vector (one section, h5)
            now = millis()
            self._store_cmd(L, T, R, rx_ms=now)
        else:
            self._store_cmd(L, T, R)
            now = millis()
        if abs(L) + abs(T) + abs(R) > NONZERO_POWER:
            self.last_non_zero_cmd_ms_ = now
            p = self.power
            if self.fixes.h18:  # fix h18: claim (check-and-switch in one step with loop's)
                if self.auto_power and p is not None and p.claim_rail():
                    self.needs_reinit_ = True
            elif self.auto_power and p is not None and not p.system_enabled():
                p.set_system_enabled(True)  # [H18] loop, deciding meanwhile, may switch it off
                self.needs_reinit_ = True
        if self.task is not None:
            xTaskNotifyGive(self.task)

    def signal_power_restored(self) -> None:
        """The rail came back: re-init the PCA9685 on the next pass."""
        self.needs_reinit_ = True
        if self.task is not None:
            xTaskNotifyGive(self.task)

    def wants_peripheral_power(self, now_ms: int) -> bool:
        """Auto-power off, a non-zero command, or one younger than the idle timeout."""
        if not self.auto_power:
            return True
        L, T, R = self._load_cmd()
        if abs(L) + abs(T) + abs(R) > NONZERO_POWER:
            return True
        return now_ms - self.last_non_zero_cmd_ms_ < self.idle_timeout_ms

    def get_last_vec_cmd(self) -> tuple[float, float, float]:
        """The stored (clamped) command."""
        return self._load_cmd()

    def request_sleep(self) -> None:
        """Sticky sleep request: the task parks on its next pass (no notification)."""
        self.sleep_requested_ = True

    def is_idle(self) -> bool:
        """Parked after a sleep request (never true in normal running)."""
        return bool(self.idle_)

    # ---- the command vector ---------------------------------------------------------------
    def _store_cmd(self, L: float, T: float, R: float, rx_ms: int | None = None) -> None:
        if self.fixes.h5:
            portENTER_CRITICAL(self.cmd_mux_)
            self.cmd_.update(longitudinal=L, lateral=T, rotational=R)
            if rx_ms is not None:
                self.last_cmd_rx_ms_ = rx_ms
            portEXIT_CRITICAL(self.cmd_mux_)
        else:  # three separate volatile stores (MotionService.cpp:56-67)
            self.cmd_.longitudinal = L
            self.cmd_.lateral = T
            self.cmd_.rotational = R
            if rx_ms is not None:
                self.last_cmd_rx_ms_ = rx_ms

    def _deadman_clear(self, now: int, teleop: int) -> bool:
        """Fix h4: zero the command if no command arrived for ``teleop`` ms, checked and
        cleared in one cmdMux_ section, so a command landing meanwhile is never overwritten."""
        portENTER_CRITICAL(self.cmd_mux_)
        stale = now - self.last_cmd_rx_ms_ > teleop
        if stale:  # (re-read in this section: it is the command the deadman replaces)
            cur = self.cmd_.snapshot()
            stale = any(abs(v) > NONZERO_TELEOP for v in cur.values())
        if stale:
            if self.fixes.h5:
                self.cmd_.update(longitudinal=0.0, lateral=0.0, rotational=0.0)
            else:
                self.cmd_.longitudinal = 0.0
                self.cmd_.lateral = 0.0
                self.cmd_.rotational = 0.0
        portEXIT_CRITICAL(self.cmd_mux_)
        return stale

    def _load_cmd(self) -> tuple[float, float, float]:
        if self.fixes.h5:
            portENTER_CRITICAL(self.cmd_mux_)
            s = self.cmd_.snapshot()
            portEXIT_CRITICAL(self.cmd_mux_)
            return s["longitudinal"], s["lateral"], s["rotational"]
        L = self.cmd_.longitudinal
        T = self.cmd_.lateral
        R = self.cmd_.rotational
        return L, T, R

    # ---- the task -------------------------------------------------------------------------
    def _task(self, _arg: Any) -> None:
        I2C_LOCK(None)
        self.lib.begin()
        I2C_UNLOCK()
        cfg = self.cfg_
        dead = consumer_deadband(cfg.input_deadband)
        kp = cfg.heading_kp
        kd = cfg.heading_kd
        wait_ticks = pdMS_TO_TICKS(consumer_motion_wait_ms(cfg.control_rate_hz))
        if self.fixes.h19 and wait_ticks == 0:  # fix h19: never a zero-tick wait (H19)
            wait_ticks = 1
        hh = HEADING_HOLD
        last_yaw_valid = False
        last_yaw_deg = 0.0
        last_tick = last_command = millis()
        yaw_rate_filt = 0.0
        response_filt = RESPONSE_INIT
        rot_corr_filt = 0.0
        hold_active = False
        target_deg = 0.0
        out = [0.0, 0.0, 0.0]
        retry = False
        st = self.stats
        k = current_kernel()
        while True:
            ulTaskNotifyTake(pdTRUE, 0 if retry else wait_ticks)
            retry = False
            st.iterations += 1
            st.wake_ns.append(k.now_ns)
            if self.sleep_requested_:
                stopped = False
                if I2C_LOCK(LOCK_SLEEP_MS):
                    self.lib.motors_stop_all()
                    I2C_UNLOCK()
                    stopped = True
                if stopped or not self.fixes.h20:  # [H20] idle even if the stop timed out
                    self.idle_ = True
                vTaskDelay(pdMS_TO_TICKS(SLEEP_POLL_MS))
                continue
            if self.needs_reinit_:
                self._reinit()
            L, T, R = self._load_cmd()
            if self.record_commands:
                st.commands_seen.append((L, T, R))
            now = millis()
            teleop = cfg.teleop_timeout_ms
            if abs(L) > NONZERO_TELEOP or abs(T) > NONZERO_TELEOP or abs(R) > NONZERO_TELEOP:
                last_command = now
                if self.fixes.h4 and teleop > 0 and now - self.last_cmd_rx_ms_ > teleop:
                    if self._deadman_clear(now, teleop):  # fix h4: the deadman
                        L = T = R = 0.0
                        st.deadman_stops += 1
                    else:  # a command landed since the load: act on it
                        L, T, R = self._load_cmd()
            elif teleop > 0 and now - last_command > teleop:
                # the local copies only (already zero): no deadman [defect]; svc-motion-odom.md
                # 2.4 step 5 reads as if the stored command were zeroed: the firmware does not
                L = T = R = 0.0
            cost("motion.control")
            m = math.sqrt(L * L + T * T)
            has_translation = m > dead
            hold_allowed = m > hh.min_translation
            has_rot = abs(R) > dead
            rot_final, Lr, Tr = R, L, T
            psi = self.pose.get().yaw_rad if self.pose is not None else 0.0
            psi_deg = psi * 180.0 / math.pi
            if cfg.field_centric:  # the mirror image of a world->body rotation [defect kept]
                c, s = math.cos(psi), math.sin(psi)
                Lr = L * c + T * s
                Tr = -L * s + T * c
            dt = _clamp((now - last_tick) / 1000.0, DT_MIN_S, DT_MAX_S)
            last_tick = now
            rate = _wrap180(psi_deg - last_yaw_deg) / dt if last_yaw_valid else 0.0
            last_yaw_deg = psi_deg
            last_yaw_valid = True
            yaw_rate_filt = YAW_RATE_KEEP * yaw_rate_filt + (1.0 - YAW_RATE_KEEP) * rate
            if cfg.heading_hold_enabled and hold_allowed and not has_rot:
                if not hold_active:
                    target_deg = psi_deg
                    hold_active = True
                    rot_corr_filt = 0.0
                e = _wrap180(target_deg - psi_deg)
                if abs(e) < hh.yaw_deadband_deg:
                    e = 0.0
                u_raw = kp * e - kd * yaw_rate_filt
                if abs(u_raw) > RESPONSE_UPDATE_MIN:
                    response_now = abs(yaw_rate_filt) / (abs(u_raw) + RESPONSE_DEN_GUARD)
                    response_filt = (1.0 - RESPONSE_EMA) * response_filt \
                        + RESPONSE_EMA * response_now
                resp_scale = _clamp(hh.response_target_dps / (response_filt + 1.0),
                                    RESP_SCALE_MIN, RESP_SCALE_MAX)
                speed_scale = 1.0 - SPEED_SCALE_SLOPE * min(m, 1.0)
                u = _clamp(u_raw * resp_scale * speed_scale, -hh.correction_limit,
                           hh.correction_limit)
                rot_corr_filt = (1.0 - ROT_CORR_EMA) * rot_corr_filt + ROT_CORR_EMA * u
                rot_final = rot_corr_filt
            else:
                hold_active = False
                target_deg = psi_deg
                rot_corr_filt = 0.0
            written = list(out)
            if cfg.slew_limit_enabled:
                step = consumer_slew_step(cfg.slew_rate, cfg.control_rate_hz)
                out = [_approach(out[0], Lr, step), _approach(out[1], Tr, step),
                       _approach(out[2], rot_final, step)]
            else:
                out = [Lr, Tr, rot_final]
            if not I2C_LOCK(LOCK_OUTPUT_MS):
                st.lock_timeouts += 1
                st.timeout_ns.append(k.now_ns)
                if self.fixes.h3:  # fix h3: roll the slew back and retry at once
                    out = written
                    retry = True
                continue  # [H3] the previous PCA9685 output stays applied
            if self.power is not None and not self.power.system_enabled():
                self.lib.motors_stop_all()
            elif not has_translation and not has_rot and abs(rot_final) <= dead:
                out = [0.0, 0.0, 0.0]
                self.lib.motors_stop_all()
            else:
                cost("motion.drive_mix")
                self.lib.drive(_clamp(out[0], -1.0, 1.0), _clamp(out[1], -1.0, 1.0),
                               _clamp(out[2], -1.0, 1.0), 1.0)
            I2C_UNLOCK()
            st.writes += 1
            st.write_ns.append(k.now_ns)

    def _reinit(self) -> None:
        """Rail restored: settle, then PCA9685 begin under a 100 ms lock."""
        if not self.fixes.h3:
            self.needs_reinit_ = False  # [H3] cleared before the lock attempt
        vTaskDelay(pdMS_TO_TICKS(self.settle_ms))
        if I2C_LOCK(LOCK_REINIT_MS):
            self.lib.begin()
            I2C_UNLOCK()
            if self.fixes.h3:
                self.needs_reinit_ = False
            self.stats.reinits += 1
        else:
            self.stats.reinits_lost += 0 if self.fixes.h3 else 1
