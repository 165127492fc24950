"""CalibService: the kinematic calibration state machine ticked from loop(), fed by tag sightings.

svc-motion-odom.md section 5 (CalibService.cpp). `trigger`/`cancel` run in async_tcp (WebSocket
text `{"cmd":"calibrate"}`), `on_april_tags` on `cam` (core 0: the first hit, if at least 50 mm,
stored under ``tagMux_``), `tick` in loopTask every ~2 ms: the tag intake, then the phase table
(forward 0.35 for 400 ms and back, +0.35 rotation to 45 degrees or 5 s and back, lateral 0.35
for 300 ms and back, 600 ms settles), the fit, kinematics.cfg and the `calib_status` texts.
The phase and its timers are plain data written by loopTask and async_tcp (H6): instrumented.
async_tcp (priority 10) can preempt a tick after it read the phase: a cancel stops the motors
and sets IDLE, then the resumed tick acts on the phase it read (a move command, or the next
phase). Fix h6 (with WiFiService's guard): trigger, cancel and tick serialise on a mutex, so a
cancel lands between two ticks, never inside one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from emu.arduino import Serial, millis
from emu.freertos import (
    portENTER_CRITICAL,
    portEXIT_CRITICAL,
    portMAX_DELAY,
    portMUX_TYPE,
    xSemaphoreCreateMutex,
    xSemaphoreGive,
    xSemaphoreTake,
)
from emu.shared import Shared, shared_field
from services.config.kinematics_cfg import load_kinematics, save_kinematics
from services.core.kinematic_model import KinematicModel
from services.costs import cost
from services.fixes import FAITHFUL, FirmwareFixes
from services.net.ws_text import CalibStatus

K_POWER = 0.35
K_MOVE_MS = 400
K_LAT_MOVE_MS = 300
K_SETTLE_MS = 600
K_WAIT_MS = 4000
K_ROT_TIMEOUT_MS = 5000
K_TARGET_ROT_RAD = 0.7854
K_HEADING_KP = 1.2
TRIM_CLAMP = 0.4
TAG_MIN_MM = 50.0
TAG_CACHE_MS = 3000
RETURN_TOL_RAD = 0.05
FIT_MIN_FWD_MM = 2.0
FIT_MIN_ROT_RAD = 0.05
FIT_MIN_LAT_RAD = 0.05
FIT_MIN_LAT_MM = 5.0
T_ROT_MIN_MS = 50

(IDLE, WAIT_TAG, FWD_PRE, FWD_MOVE, FWD_POST, FWD_BACK, FWD_BACK_SETTLE, ROT_PRE, ROT_CW,
 ROT_POST, ROT_BACK, ROT_BACK_SETTLE, LAT_PRE, LAT_MOVE, LAT_POST, LAT_BACK, LAT_BACK_SETTLE,
 FIT_SAVE, DONE, CALIB_ERROR) = range(20)
ACCUMULATE = frozenset({WAIT_TAG, FWD_PRE, FWD_POST, ROT_PRE, LAT_PRE, LAT_POST})

ERRORS = {
    "no_tag": "No AprilTag visible. Place robot ~300 mm in front of a tag.",
    "fwd_pre": "Tag not visible — point camera at AprilTag",
    "fwd_post": "Tag lost after forward move — ensure tag stays in view",
    "lat_pre": "Tag not visible before lateral move",
    "lat_post": "Tag lost after lateral move",
    "fwd_small": "Forward movement too small — check motors and tag distance",
    "rot_small": "Rotation too small — IMU may not be working or motors are stalled",
}
"""The error texts (CalibService.cpp:175, 183, 210, 292, 318, 355, 365)."""


def wrap_pi(a: float) -> float:
    """Wrap into (-pi, pi]."""
    while a > math.pi:
        a -= 2 * math.pi
    while a <= -math.pi:
        a += 2 * math.pi
    return a


@dataclass(frozen=True)
class PendingTag:
    """The latest tag sample from the camera core."""

    id: int = 0
    az_deg: float = 0.0
    dist_mm: float = 0.0
    fresh: bool = False


class CalibService:
    """The calibration state machine (CalibService.h)."""

    phase_ = shared_field(IDLE, name="CalibService.phase_")
    phase_start_ = shared_field(0, name="CalibService.phaseStart_")

    def __init__(self, fixes: FirmwareFixes = FAITHFUL) -> None:
        self.fixes = fixes
        self.step_mutex_: Any = None  # fix h6 only: the firmware has no such lock
        self.motion: Any = None
        self.bus: Any = None
        self.ws: Any = None
        self.fs: Any = None
        self.model = KinematicModel()
        self.tag_mux_ = portMUX_TYPE("CalibService.tagMux_")
        self.pending_: Shared[PendingTag] = Shared("CalibService.pendingTag_", PendingTag())
        self.acc_d = self.acc_az = 0.0
        self.acc_n = 0
        self.last_az = self.last_d = 0.0
        self.last_t = 0
        self.last_valid = False
        self.yaw_target = 0.0
        self.dist_before = self.dist_after = 0.0
        self.yaw_before = self.yaw_after = 0.0
        self.rot_move_ms = 0
        self.az_before = self.az_after = 0.0
        self.dist_avg = 0.0
        self.statuses: list[str] = []

    # ---- set-up ---------------------------------------------------------------------------
    def begin(self, motion: Any, bus: Any, ws: Any, fs: Any) -> None:
        """Store the collaborators (and the LittleFS the firmware reaches globally)."""
        self.motion, self.bus, self.ws, self.fs = motion, bus, ws, fs
        if self.fixes.h6 and self.step_mutex_ is None:
            self.step_mutex_ = xSemaphoreCreateMutex()

    def _serialised(self, step: Any) -> None:
        """Fix h6: run ``step`` holding the mutex that trigger, cancel and tick share."""
        if self.step_mutex_ is None:
            self.step_mutex_ = xSemaphoreCreateMutex()
        xSemaphoreTake(self.step_mutex_, portMAX_DELAY)
        try:
            step()
        finally:
            xSemaphoreGive(self.step_mutex_)

    def load_from_flash(self) -> bool:
        """Parse /config/kinematics.cfg; returns the calibrated flag."""
        if self.fs is None or not load_kinematics(self.fs, self.model):
            return False
        m = self.model
        Serial.printf("[Calib] loaded: fwd=%.1f lat=%.1f rot=%.4f mm/s & rad/s\n",
                      m.k_lin_fwd_mm_s, m.k_lin_lat_mm_s, m.k_rot_rad_s)
        return True

    # ---- control (async_tcp) --------------------------------------------------------------
    def is_running(self) -> bool:
        """Phase is not IDLE, DONE or CALIB_ERROR."""
        return self.phase_ not in (IDLE, DONE, CALIB_ERROR)

    def trigger(self) -> None:
        """Start a calibration (ignored while one runs)."""
        if self.fixes.h6:
            self._serialised(self._trigger)
        else:
            self._trigger()

    def _trigger(self) -> None:
        if self.is_running():
            return
        Serial.println("[Calib] started — place robot ~300mm in front of AprilTag")
        self._advance(WAIT_TAG)
        self._status(CalibStatus("running", "waiting_tag", 0))

    def cancel(self) -> None:
        """Stop a running calibration: motors zero, phase IDLE, idle status."""
        if self.fixes.h6:
            self._serialised(self._cancel)
        else:
            self._cancel()

    def _cancel(self) -> None:
        if not self.is_running():
            return
        self.motion.set_command_vec(0.0, 0.0, 0.0)
        self.phase_ = IDLE
        Serial.println("[Calib] cancelled")
        self._status(CalibStatus("idle"))

    # ---- tag intake (cam, core 0) ---------------------------------------------------------
    def on_april_tags(self, n: int, hits: Any) -> None:
        """Keep the first hit (any id) when running and at least 50 mm away."""
        if n <= 0 or not self.is_running():
            return
        h = hits[0]
        if h.dist_mm < TAG_MIN_MM:
            return
        portENTER_CRITICAL(self.tag_mux_)
        self.pending_.set(PendingTag(h.id, h.az_deg, h.dist_mm, True))
        portEXIT_CRITICAL(self.tag_mux_)

    # ---- helpers --------------------------------------------------------------------------
    def _status(self, st: CalibStatus) -> None:
        text = st.encode()
        self.statuses.append(text)
        if self.ws is not None:
            self.ws.send_text(text)

    def _advance(self, nxt: int) -> None:
        self.phase_ = nxt
        self.phase_start_ = millis()
        self.acc_d = self.acc_az = 0.0
        self.acc_n = 0

    def _yaw(self) -> float:
        return self.bus.get().yaw_rad

    def _body_cmd(self, f: float, lat: float, r: float) -> None:
        psi = self._yaw()
        c, s = math.cos(psi), math.sin(psi)
        self.motion.set_command_vec(c * f - s * lat, s * f + c * lat, r)

    def _trim(self) -> float:
        rc = -K_HEADING_KP * wrap_pi(self._yaw() - self.yaw_target)
        return max(-TRIM_CLAMP, min(TRIM_CLAMP, rc))

    def _stop(self) -> None:
        self.motion.set_command_vec(0.0, 0.0, 0.0)

    def _best(self, now: int) -> tuple[float, float] | None:
        """(az, dist): the accumulator mean, else a cached tag younger than 3 s."""
        if self.acc_n >= 1:
            return self.acc_az / self.acc_n, self.acc_d / self.acc_n
        if self.last_valid and now - self.last_t < TAG_CACHE_MS:
            return self.last_az, self.last_d
        return None

    def _error(self, key: str) -> None:
        self.phase_ = CALIB_ERROR
        self._stop()
        Serial.printf("[Calib] ERROR: %s\n", ERRORS[key])
        self._status(CalibStatus("error", msg=ERRORS[key]))

    # ---- tick (loopTask) ------------------------------------------------------------------
    def tick(self) -> None:
        """One state-machine step (main.cpp:1119)."""
        if self.fixes.h6:
            self._serialised(self._tick)
        else:
            self._tick()

    def _tick(self) -> None:
        now = millis()
        portENTER_CRITICAL(self.tag_mux_)
        tag = self.pending_.get()
        if tag.fresh:
            self.pending_.set(PendingTag(tag.id, tag.az_deg, tag.dist_mm, False))
        portEXIT_CRITICAL(self.tag_mux_)
        phase = self.phase_
        fresh = tag.fresh and tag.dist_mm > TAG_MIN_MM
        if fresh:
            self.last_az, self.last_d, self.last_t, self.last_valid = \
                tag.az_deg, tag.dist_mm, now, True
            if phase in ACCUMULATE:
                self.acc_d += tag.dist_mm
                self.acc_az += tag.az_deg
                self.acc_n += 1
        if phase in (IDLE, DONE, CALIB_ERROR):
            return
        cost("calib.tick")
        el = now - self.phase_start_
        if phase == WAIT_TAG:
            if fresh:
                Serial.println("[Calib] tag acquired — running forward phase")
                self._status(CalibStatus("running", "forward", 5))
                self._advance(FWD_PRE)
            elif el > K_WAIT_MS:
                self._error("no_tag")
        elif phase == FWD_PRE:
            if el > K_SETTLE_MS:
                best = self._best(now)
                if best is None:
                    self._error("fwd_pre")
                    return
                self.dist_before = best[1]
                self.yaw_target = self._yaw()
                Serial.printf("[Calib] fwd pre: dist=%.1f mm  yaw=%.3f (n=%d)\n",
                              self.dist_before, self.yaw_target, self.acc_n)
                self._status(CalibStatus("running", "forward", 10))
                self._body_cmd(K_POWER, 0.0, 0.0)
                self._advance(FWD_MOVE)
        elif phase == FWD_MOVE:
            if el > K_MOVE_MS:
                self._stop()
                self._status(CalibStatus("running", "forward", 20))
                self._advance(FWD_POST)
            else:
                self._body_cmd(K_POWER, 0.0, self._trim())
        elif phase == FWD_POST:
            if el > K_SETTLE_MS:
                best = self._best(now)
                if best is None:
                    self._error("fwd_post")
                    return
                self.dist_after = best[1]
                Serial.printf("[Calib] fwd post: dist=%.1f mm  \u0394=%.1f mm (n=%d)\n",
                              self.dist_after, self.dist_before - self.dist_after, self.acc_n)
                self._status(CalibStatus("running", "returning", 30))
                self._body_cmd(-K_POWER, 0.0, 0.0)
                self._advance(FWD_BACK)
        elif phase == FWD_BACK:
            if el > K_MOVE_MS:
                self._stop()
                self._advance(FWD_BACK_SETTLE)
            else:
                self._body_cmd(-K_POWER, 0.0, self._trim())
        elif phase == FWD_BACK_SETTLE:
            if el > K_SETTLE_MS:
                self._status(CalibStatus("running", "rotation", 40))
                self._advance(ROT_PRE)
        elif phase == ROT_PRE:
            if el > K_SETTLE_MS:
                self.yaw_before = self._yaw()
                Serial.printf("[Calib] rot pre: yaw=%.4f rad\n", self.yaw_before)
                self._status(CalibStatus("running", "rotation", 45))
                self.motion.set_command_vec(0.0, 0.0, K_POWER)
                self._advance(ROT_CW)
        elif phase == ROT_CW:
            d = wrap_pi(self._yaw() - self.yaw_before)
            if abs(d) >= K_TARGET_ROT_RAD or el > K_ROT_TIMEOUT_MS:
                self.rot_move_ms = el
                self._stop()
                Serial.printf("[Calib] rot CW done: \u0394yaw=%.4f rad in %d ms\n", d, el)
                self._advance(ROT_POST)
        elif phase == ROT_POST:
            if el > K_SETTLE_MS:
                self.yaw_after = self._yaw()
                Serial.printf("[Calib] rot post (settled): yaw=%.4f rad\n", self.yaw_after)
                self._status(CalibStatus("running", "rotation_return", 55))
                self.motion.set_command_vec(0.0, 0.0, -K_POWER)
                self._advance(ROT_BACK)
        elif phase == ROT_BACK:
            if abs(wrap_pi(self._yaw() - self.yaw_before)) <= RETURN_TOL_RAD \
                    or el > K_ROT_TIMEOUT_MS:
                self._stop()
                self._advance(ROT_BACK_SETTLE)
        elif phase == ROT_BACK_SETTLE:
            if el > K_SETTLE_MS:
                self._status(CalibStatus("running", "lateral", 65))
                self._advance(LAT_PRE)
        elif phase == LAT_PRE:
            if el > K_SETTLE_MS:
                best = self._best(now)
                if best is None:
                    self._error("lat_pre")
                    return
                self.az_before, self.dist_avg = best
                self.yaw_target = self._yaw()
                Serial.printf("[Calib] lat pre: az=%.2f\u00b0  dist=%.1f mm  yaw=%.3f (n=%d)\n",
                              self.az_before, self.dist_avg, self.yaw_target, self.acc_n)
                self._status(CalibStatus("running", "lateral", 70))
                self._body_cmd(0.0, K_POWER, 0.0)
                self._advance(LAT_MOVE)
        elif phase == LAT_MOVE:
            if el > K_LAT_MOVE_MS:
                self._stop()
                self._advance(LAT_POST)
            else:
                self._body_cmd(0.0, K_POWER, self._trim())
        elif phase == LAT_POST:
            if el > K_SETTLE_MS:
                best = self._best(now)
                if best is None:
                    self._error("lat_post")
                    return
                self.az_after = best[0]
                self.dist_avg = (self.dist_avg + best[1]) / 2
                Serial.printf("[Calib] lat post: az=%.2f\u00b0  \u0394az=%.2f\u00b0 (n=%d)\n",
                              self.az_after, self.az_before - self.az_after, self.acc_n)
                self._status(CalibStatus("running", "lateral_return", 80))
                self._body_cmd(0.0, -K_POWER, 0.0)
                self._advance(LAT_BACK)
        elif phase == LAT_BACK:
            if el > K_LAT_MOVE_MS:
                self._stop()
                self._advance(LAT_BACK_SETTLE)
            else:
                self._body_cmd(0.0, -K_POWER, self._trim())
        elif phase == LAT_BACK_SETTLE:
            if el > K_SETTLE_MS:
                self._advance(FIT_SAVE)
        elif phase == FIT_SAVE:
            self._fit()

    def _fit(self) -> None:
        """Section 5.5: the three gains, kinematics.cfg, DONE."""
        m = self.model
        t_move = K_MOVE_MS / 1000.0
        d_d = self.dist_before - self.dist_after
        if abs(d_d) < FIT_MIN_FWD_MM:
            self._error("fwd_small")
            return
        m.k_lin_fwd_mm_s = d_d / (K_POWER * t_move)
        d_psi = wrap_pi(self.yaw_after - self.yaw_before)
        t_rot = self.rot_move_ms / 1000.0 if self.rot_move_ms > T_ROT_MIN_MS else t_move
        if abs(d_psi) < FIT_MIN_ROT_RAD:
            self._error("rot_small")
            return
        m.k_rot_rad_s = d_psi / (K_POWER * t_rot)
        d_az = (self.az_before - self.az_after) * math.pi / 180.0
        lat = self.dist_avg * math.sin(abs(d_az))
        if abs(d_az) > FIT_MIN_LAT_RAD and lat > FIT_MIN_LAT_MM:
            m.k_lin_lat_mm_s = lat / (K_POWER * K_LAT_MOVE_MS / 1000.0)
        else:
            Serial.println("[Calib] lateral signal weak — using fwd scale for lat")
            m.k_lin_lat_mm_s = m.k_lin_fwd_mm_s
        m.calibrated = True
        cost("flash.write_file")
        if self.fs is None or not save_kinematics(self.fs, m):
            Serial.println("[Calib] ERROR: cannot open kinematics.cfg for write")
        Serial.printf("[Calib] DONE  k_fwd=%.1f  k_lat=%.1f  k_rot=%.4f  (mm/s & rad/s per unit)\n",
                      m.k_lin_fwd_mm_s, m.k_lin_lat_mm_s, m.k_rot_rad_s)
        self.phase_ = DONE
        self._status(CalibStatus("done", k_lin_fwd=m.k_lin_fwd_mm_s, k_lin_lat=m.k_lin_lat_mm_s,
                                 k_rot=m.k_rot_rad_s))
