"""PoseService: the 3-DOF pose EKF (x, y mm; yaw rad) of task `pose`, publishing to PoseBus.

svc-lidar-pose.md section 6 (PoseService.cpp), exactly as the code runs it: task "pose" (4 KiB
PSRAM stack, priority 2, core 1), vTaskDelayUntil 20 ms; dt from millis() (a cycle with dt <= 0
or > 0.5 s is skipped whole, publish included); predict with no motion model (q_pos = 2000 dt,
q_yaw = 0.001 dt); the pending tag observations (taken under ``tagMux_``); pass 1 face-yaw
updates (then OdomService::correctYawRad); pass 2 tag position updates; scan-to-map against the
arena rectangle (with the firmware's x-wall Jacobian sign); soft arena walls; the IMU bias
recalibration trigger; the localisation sweep; then PoseBus get -> x, y, yaw -> update. The
declared ToF scan-flow, kinematic and IMU-yaw models are not applied by run() and are not
ported as updates (section 6.14). Not constructed by main.cpp: the `seed` profile starts it.

The EKF state is double precision here (the firmware uses float): results agree to ~1e-6
relative. The tag structures are instrumented and guarded by their spinlocks (``tagMux_`` for
the pending observations written by `cam` on core 0, ``mapMux_`` for the tag map); the arena
size and the sweep flags are plain shared fields, as in the firmware.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from emu.arduino import Serial, millis
from emu.freertos import (
    cpu_us,
    pdMS_TO_TICKS,
    portENTER_CRITICAL,
    portEXIT_CRITICAL,
    portMUX_TYPE,
    vTaskDelayUntil,
    xTaskGetTickCount,
)
from emu.shared import Shared, shared_field
from services.core.odometry_lib import Pose2D
from services.costs import COSTS, cost
from services.fixes import FAITHFUL, FirmwareFixes
from services.util.task_util import STACK_KB, CreateTaskPSRAM

TASK_NAME = "pose"
TASK_STACK = STACK_KB(4)
TASK_PRIO = 2
TASK_CORE = 1
PERIOD_MS = 20

MAX_TAGS = 16
MAX_PENDING = 4
TAG_MIN_DIST_MM = 50.0
P_INIT = (200000.0, 0.0, 0.0, 200000.0, 0.0, 1.0)  # p00 p01 p02 p11 p12 p22 (PoseService.h)
P_RESET = (400.0, 0.0, 0.0, 400.0, 0.0, 1.0)

# section 6.15, the constants run() uses
Q_POS_PER_S = 2000.0
Q_YAW_PER_S = 0.001
R_TAG_POS_BASE, R_TAG_POS_DIST, R_TAG_POS_ANG = 200.0, 0.002, 1000.0
R_TAG_YAW_BASE, R_TAG_YAW_ANG = 0.005, 0.4
FACE_GATE_DEG = 65.0
FACE_RESET_INNOV = 0.52
FACE_RESET_P22 = 0.01
FACE_RESET_TO = 0.5
ARENA_MARGIN_MM = 80.0
TAG_LEARN_MAX_P = 200000.0
SCAN_MAX_P22 = 0.1
SCAN_ROWS = (2, 3, 4)
SCAN_MAX_THETA = 0.22
SCAN_MIN_MM, SCAN_MAX_MM = 80, 2200
SCAN_MIN_RE = 10.0
RAY_HORIZON = 6000.0
SCAN_GATE_MM, SCAN_GATE_WIDE_MM, SCAN_WIDE_P = 200.0, 500.0, 50000.0
TANGENT_SKIP, SCAN_YAW_MIN_COS = 0.1, 0.5
R_SCAN_BASE, R_SCAN_DIST = 1600.0, 0.003
HEADING_MIN_BEAMS, HEADING_LOCK_MM, HEADING_P22 = 8, 30.0, 0.01
R_ARENA_WALL = 100.0
RECAL_P_POS, RECAL_P22, RECAL_HOLD_MS = 500.0, 0.003, 5000
SWEEP_RESID_OK_MM, SWEEP_MIN_BEAMS = 80.0, 6
SWEEP_DONE_P22, SWEEP_DONE_POS = 0.008, 15000.0
SWEEP_MIN_YAW, SWEEP_MAX_YAW = 2 * math.pi - 0.5, 2 * math.pi + 0.5
SWEEP_ROT_SPEED = 0.12
P_FLOOR_POS, P_FLOOR_YAW = 1.0, 1e-6
S_MIN = 1e-9
DT_MAX_S = 0.5

# applyArenaLayout: id -> (x as a fraction of W, y as a fraction of H, face deg)
ARENA_LAYOUT: tuple[tuple[int, float, float, float], ...] = (
    (0, 1 / 3, 1.0, 270.0), (1, 2 / 3, 1.0, 270.0), (2, 1.0, 2 / 3, 180.0),
    (3, 1.0, 1 / 3, 180.0), (4, 2 / 3, 0.0, 90.0), (5, 1 / 3, 0.0, 90.0),
    (6, 0.0, 1 / 3, 0.0), (7, 0.0, 2 / 3, 0.0),
)
"""The eight wall tags, two per wall at the thirds (section 6.8)."""


def wrap_pi(a: float) -> float:
    """Wrap into [-pi, pi] with repeated +-2 pi (the firmware's loop)."""
    while a > math.pi:
        a -= 2 * math.pi
    while a < -math.pi:
        a += 2 * math.pi
    return a


@dataclass(frozen=True)
class TagObs:
    """One pending tag observation (id, bearing deg +right, range mm, face yaw deg, millis)."""

    id: int
    az_deg: float
    dist_mm: float
    tag_yaw_deg: float
    t_ms: int


@dataclass(frozen=True)
class TagEntry:
    """One tag of the map: world position, face direction (rad), known flag."""

    x: float = 0.0
    y: float = 0.0
    face_rad: float = 0.0
    known: bool = False


@dataclass
class PoseStats:
    """Test-side counters (not firmware state)."""

    cycles: int = 0
    skipped: int = 0
    yaw_updates: int = 0
    pos_updates: int = 0
    scan_beams: int = 0
    wall_updates: int = 0
    publish_ms: list[int] = field(default_factory=list)


class PoseService:
    """The EKF, its tag intake and tag map, and the pose task (PoseService.h)."""

    arena_w_ = shared_field(0.0, name="PoseService.arenaW_")
    arena_h_ = shared_field(0.0, name="PoseService.arenaH_")
    sweep_active_ = shared_field(False, name="PoseService.sweepActive_")

    def __init__(self, fixes: FirmwareFixes = FAITHFUL) -> None:
        self.fixes = fixes
        self.x = 0.0
        self.y = 0.0
        self.yaw = 0.0
        self.p00, self.p01, self.p02, self.p11, self.p12, self.p22 = P_INIT
        self.tag_mux_ = portMUX_TYPE("PoseService.tagMux_")
        self.map_mux_ = portMUX_TYPE("PoseService.mapMux_")
        self.pending_: Shared[tuple[TagObs, ...]] = Shared("PoseService.pending_", ())
        self.map_: Shared[tuple[TagEntry, ...]] = Shared("PoseService.tagMap_",
                                                         (TagEntry(),) * MAX_TAGS)
        self.known_count = 0
        self.last_scan_gen = 0xFFFFFFFF
        self.last_scan_beams = 0
        self.last_scan_mean_resid = 999.0
        self.recal_start_ms = 0
        self.prev_ms = 0
        self.sweep_accum = 0.0
        self.sweep_last = 0.0
        self.sweep_tag_seen = False
        self.on_sweep_done: Any = None
        self.bus: Any = None
        self.motion: Any = None
        self.lidar: Any = None
        self.odom: Any = None
        self.task: Any = None
        self._grid = [0] * 64
        self._n_updates = 0
        self._n_beams = 0
        self.stats = PoseStats()

    # ---- set-up ---------------------------------------------------------------------------
    def begin(self, bus: Any, motion: Any, model: Any, lidar: Any, odom: Any) -> bool:
        """Store the collaborators (``model`` is never used) and create the pose task."""
        self.bus, self.motion, self.lidar, self.odom = bus, motion, lidar, odom
        out: list[Any] = [None]
        ok = CreateTaskPSRAM(self._task, TASK_NAME, TASK_STACK, None, TASK_PRIO, TASK_CORE, out)
        self.task = out[0]
        return ok

    def reset_pose(self) -> None:
        """x = y = yaw = 0, P = diag(400, 400, 1)."""
        self.x = self.y = self.yaw = 0.0
        self.p00, self.p01, self.p02, self.p11, self.p12, self.p22 = P_RESET

    def define_tag(self, tag_id: int, x: float, y: float, face_deg: float) -> None:
        """Store one tag (id < 16) under mapMux_ and log it."""
        if tag_id >= MAX_TAGS:
            return
        portENTER_CRITICAL(self.map_mux_)
        m = list(self.map_.get())
        new = not m[tag_id].known
        m[tag_id] = TagEntry(x, y, math.radians(face_deg), True)
        self.map_.set(tuple(m))
        portEXIT_CRITICAL(self.map_mux_)
        if new:
            self.known_count += 1
        Serial.printf("[Pose] tag %u defined at world (%.0f, %.0f) face=%.1f deg\n",
                      tag_id, x, y, face_deg)

    def reset_map(self) -> None:
        """All 16 tags unknown."""
        portENTER_CRITICAL(self.map_mux_)
        self.map_.set((TagEntry(),) * MAX_TAGS)
        portEXIT_CRITICAL(self.map_mux_)
        self.known_count = 0

    def apply_arena_layout(self, w: float, h: float, corner: float = 0.0) -> None:
        """Arena size and the eight wall tags at the thirds (``corner`` is ignored)."""
        self.arena_w_ = w
        self.arena_h_ = h
        self.reset_map()
        for tag_id, fx, fy, face in ARENA_LAYOUT:
            self.define_tag(tag_id, fx * w, fy * h, face)
        Serial.printf("[Arena] layout applied W=%.0f H=%.0f (2-per-wall thirds)\n", w, h)

    # ---- tag intake (cam, core 0) ---------------------------------------------------------
    def on_april_tags(self, n: int, hits: Any) -> None:
        """TagCallback: replace the pending set with the first 4 usable hits (n = 0: no-op)."""
        if n == 0:
            return
        now = millis()
        keep = []
        for h in list(hits)[:n]:
            if h.id < MAX_TAGS and h.dist_mm >= TAG_MIN_DIST_MM and len(keep) < MAX_PENDING:
                keep.append(TagObs(h.id, h.az_deg, h.dist_mm, h.tag_yaw_deg, now))
        portENTER_CRITICAL(self.tag_mux_)
        self.pending_.set(tuple(keep))
        portEXIT_CRITICAL(self.tag_mux_)

    def _take_obs(self) -> tuple[TagObs, ...]:
        portENTER_CRITICAL(self.tag_mux_)
        obs = self.pending_.get()
        if obs:
            self.pending_.set(())
        portEXIT_CRITICAL(self.tag_mux_)
        return obs

    def _tag(self, tag_id: int) -> TagEntry:
        portENTER_CRITICAL(self.map_mux_)
        e = self.map_.get()[tag_id]
        portEXIT_CRITICAL(self.map_mux_)
        return e

    # ---- EKF ------------------------------------------------------------------------------
    def predict(self, dx: float, dy: float, dyaw: float, q_pos: float, q_yaw: float) -> None:
        """Section 6.3, in order, with the p00/p11 Jacobian terms omitted as in the code."""
        self.x += dx
        self.y += dy
        self.yaw = wrap_pi(self.yaw + dyaw)
        self.p00 += q_pos
        self.p11 += q_pos
        self.p22 += q_yaw
        p02, p12, p22 = self.p02, self.p12, self.p22
        self.p01 += dx * p02 - dy * p12 - dy * dx * p22
        self.p02 += -dy * p22
        self.p12 += dx * p22

    def update(self, h0: float, h1: float, h2: float, nu: float, r: float) -> None:
        """Scalar update (section 6.4); yaw is not wrapped here."""
        p00, p01, p02, p11, p12, p22 = self.p00, self.p01, self.p02, self.p11, self.p12, self.p22
        a0 = p00 * h0 + p01 * h1 + p02 * h2
        a1 = p01 * h0 + p11 * h1 + p12 * h2
        a2 = p02 * h0 + p12 * h1 + p22 * h2
        s = h0 * a0 + h1 * a1 + h2 * a2 + r
        if s < S_MIN:
            return
        k0, k1, k2 = a0 / s, a1 / s, a2 / s
        self.x += k0 * nu
        self.y += k1 * nu
        self.yaw += k2 * nu
        self.p00 = max(p00 - k0 * a0, P_FLOOR_POS)
        self.p01 = p01 - k0 * a1
        self.p02 = p02 - k0 * a2
        self.p11 = max(p11 - k1 * a1, P_FLOOR_POS)
        self.p12 = p12 - k1 * a2
        self.p22 = max(p22 - k2 * a2, P_FLOOR_YAW)

    def ray_cast(self, x: float, y: float, beta: float) -> tuple[float, bool]:
        """Range to the arena rectangle's edge lines along beta and whether an x-wall won."""
        w, h = self.arena_w_, self.arena_h_
        t, x_wall = RAY_HORIZON + 1.0, False
        c, s = math.cos(beta), math.sin(beta)
        if c > 1e-4:
            cand = (w - x) / c
            if 0 < cand < t:
                t, x_wall = cand, True
        elif c < -1e-4:
            cand = -x / c
            if 0 < cand < t:
                t, x_wall = cand, True
        if s > 1e-4:
            cand = (h - y) / s
            if 0 < cand < t:
                t, x_wall = cand, False
        elif s < -1e-4:
            cand = -y / s
            if 0 < cand < t:
                t, x_wall = cand, False
        return (t if t < RAY_HORIZON else math.nan), x_wall

    # ---- the cycle ------------------------------------------------------------------------
    def _task(self, _arg: Any) -> None:
        last = [xTaskGetTickCount()]
        period = pdMS_TO_TICKS(PERIOD_MS)
        while True:
            vTaskDelayUntil(last, period)
            self.run_cycle()

    def run_cycle(self) -> None:
        """One pass of run() after the delay (section 6.2)."""
        now = millis()
        dt = (now - self.prev_ms) / 1000.0
        self.prev_ms = now
        st = self.stats
        if dt <= 0.0 or dt > DT_MAX_S:
            st.skipped += 1
            return
        st.cycles += 1
        cost("pose.cycle")
        self._n_updates = self._n_beams = 0
        self.predict(0.0, 0.0, 0.0, Q_POS_PER_S * dt, Q_YAW_PER_S * dt)
        obs = self._take_obs()
        if self.sweep_active_ and obs:
            self.sweep_tag_seen = True
        known = [(o, e) for o in obs for e in (self._tag(o.id),)
                 if e.known and abs(o.tag_yaw_deg) < FACE_GATE_DEG]
        if self._face_yaw_pass(known) and self.odom is not None:
            self.odom.correct_yaw_rad(self.yaw)
        self._position_pass(known)
        self._scan_match()
        self._soft_walls()
        self._recal_trigger()
        self._sweep()
        self._charge()
        self._publish()

    def _charge(self) -> None:
        """The CPU time of this cycle's updates and scan beams, as one annotation."""
        u, b = COSTS["pose.update"], COSTS["pose.scan_beam"]
        n_u, n_b = self._n_updates, self._n_beams
        if n_u or n_b:
            cpu_us(u.us * n_u + b.us * n_b, u.jitter_us + b.jitter_us)

    def _face_yaw_pass(self, known: list[tuple[TagObs, TagEntry]]) -> bool:
        any_update = False
        for o, e in known:
            a = math.radians(o.tag_yaw_deg)
            z = wrap_pi(e.face_rad + a - math.pi)
            nu = wrap_pi(z - self.yaw)
            if abs(nu) > FACE_RESET_INNOV and self.p22 < FACE_RESET_P22:
                self.p22 = FACE_RESET_TO
                Serial.printf("[Pose] face-yaw reset: tag%u innov=%.1fdeg\n", o.id,
                              math.degrees(nu))
            self._n_updates += 1
            self.update(0.0, 0.0, 1.0, nu, R_TAG_YAW_BASE + R_TAG_YAW_ANG * a * a)
            self.stats.yaw_updates += 1
            any_update = True
        return any_update

    def _position_pass(self, known: list[tuple[TagObs, TagEntry]]) -> None:
        w, h = self.arena_w_, self.arena_h_
        for o, e in known:
            d = o.dist_mm
            az = math.radians(o.az_deg)
            a = math.radians(o.tag_yaw_deg)
            tbx, tby = d * math.cos(az), -d * math.sin(az)
            c, s = math.cos(self.yaw), math.sin(self.yaw)
            zx = e.x - (c * tbx - s * tby)
            zy = e.y - (s * tbx + c * tby)
            r = R_TAG_POS_BASE + R_TAG_POS_DIST * d * d + R_TAG_POS_ANG * a * a
            m = ARENA_MARGIN_MM
            if zx < -m or zx > w + m or zy < -m or zy > h + m:
                continue
            self._n_updates += 2
            self.update(1.0, 0.0, 0.0, zx - self.x, r)
            self.update(0.0, 1.0, 0.0, zy - self.y, r)
            self.stats.pos_updates += 1

    def _scan_match(self) -> None:
        lidar = self.lidar
        w, h = self.arena_w_, self.arena_h_
        if lidar is None or w <= 0 or h <= 0 or self.p22 > SCAN_MAX_P22:
            return
        gen = lidar.generation()
        if gen == self.last_scan_gen:
            return
        self.last_scan_gen = gen
        g = self._grid
        if not lidar.get_grid(g):
            return
        lib = lidar.lib
        psi_o = math.radians(lib.cal.yaw_off_deg)
        az = [lib.azimuth_rad(c) for c in range(8)]
        gate = SCAN_GATE_WIDE_MM if self.p00 > SCAN_WIDE_P or self.p11 > SCAN_WIDE_P \
            else SCAN_GATE_MM
        self.last_scan_beams = 0
        self.last_scan_mean_resid = 999.0
        attempted = good = 0
        sum_all = sum_good = 0.0
        for row in SCAN_ROWS:
            th = lib.elevation_rad(row)
            if abs(th) > SCAN_MAX_THETA:
                continue
            cth = math.cos(th)
            for col in range(8):
                rm = g[row * 8 + col]
                if rm < SCAN_MIN_MM or rm > SCAN_MAX_MM:
                    continue
                self._n_beams += 1
                rm_h = rm * cth
                beta = self.yaw + psi_o + az[col]
                re, x_wall = self.ray_cast(self.x, self.y, beta)
                if not math.isfinite(re) or re < SCAN_MIN_RE:
                    continue
                nu = rm_h - re
                attempted += 1
                sum_all += abs(nu)
                if abs(nu) > gate:
                    continue
                cb, sb = math.cos(beta), math.sin(beta)
                if x_wall:
                    if abs(cb) < TANGENT_SKIP:
                        continue
                    hv = (-1.0 / cb, 0.0, -re * sb / cb if abs(cb) >= SCAN_YAW_MIN_COS else 0.0)
                else:
                    if abs(sb) < TANGENT_SKIP:
                        continue
                    hv = (0.0, -1.0 / sb, -re * cb / sb if abs(sb) >= SCAN_YAW_MIN_COS else 0.0)
                self.update(hv[0], hv[1], hv[2], nu, R_SCAN_BASE + R_SCAN_DIST * rm * rm)
                sum_good += abs(nu)
                good += 1
        self.stats.scan_beams += good
        self.last_scan_beams = good
        self.last_scan_mean_resid = sum_all / attempted if attempted else 999.0
        if (self.odom is not None and good >= HEADING_MIN_BEAMS
                and sum_good / good < HEADING_LOCK_MM and self.p22 < HEADING_P22):
            self.odom.correct_yaw_rad(self.yaw)

    def _soft_walls(self) -> None:
        w, h = self.arena_w_, self.arena_h_
        if w > 0:
            if self.x < 0:
                self.update(1.0, 0.0, 0.0, -self.x, R_ARENA_WALL)
                self.stats.wall_updates += 1
            if self.x > w:
                self.update(1.0, 0.0, 0.0, w - self.x, R_ARENA_WALL)
                self.stats.wall_updates += 1
        if h > 0:
            if self.y < 0:
                self.update(0.0, 1.0, 0.0, -self.y, R_ARENA_WALL)
                self.stats.wall_updates += 1
            if self.y > h:
                self.update(0.0, 1.0, 0.0, h - self.y, R_ARENA_WALL)
                self.stats.wall_updates += 1

    def _recal_trigger(self) -> None:
        if self.odom is not None and self.p00 < RECAL_P_POS and self.p11 < RECAL_P_POS \
                and self.p22 < RECAL_P22:
            now = millis()
            if self.recal_start_ms == 0:
                self.recal_start_ms = now
            elif now - self.recal_start_ms > RECAL_HOLD_MS:
                Serial.println("[Pose] EKF converged — recalibrating IMU bias")
                self.odom.recalibrate_bias()
                self.recal_start_ms = 0
        else:
            self.recal_start_ms = 0

    # ---- localisation sweep (section 6.12) ------------------------------------------------
    def start_loc_sweep(self) -> None:
        """Begin a spin-in-place sweep (no text command reaches it in this build)."""
        if not self.sweep_active_:
            self.sweep_accum = 0.0
            self.sweep_last = self.yaw
            self.sweep_tag_seen = False
            self.sweep_active_ = True
            Serial.println("[Pose] Localization sweep started")

    def stop_loc_sweep(self) -> None:
        """End the sweep and stop the motors."""
        if self.sweep_active_:
            self.sweep_active_ = False
            if self.motion is not None:
                self.motion.set_command_vec(0.0, 0.0, 0.0)

    def _sweep(self) -> None:
        if not self.sweep_active_:
            return
        self.sweep_accum += abs(wrap_pi(self.yaw - self.sweep_last))
        self.sweep_last = self.yaw
        full = self.sweep_accum >= SWEEP_MAX_YAW
        good_fit = (self.last_scan_beams >= SWEEP_MIN_BEAMS
                    and self.last_scan_mean_resid < SWEEP_RESID_OK_MM)
        tight = (self.p22 < SWEEP_DONE_P22 and self.p00 < SWEEP_DONE_POS
                 and self.p11 < SWEEP_DONE_POS and self.sweep_accum > SWEEP_MIN_YAW)
        converged = tight and good_fit and self.sweep_tag_seen
        if converged or full:
            self.sweep_active_ = False
            if self.motion is not None:
                self.motion.set_command_vec(0.0, 0.0, 0.0)
            if not converged:
                self.p00 = self.p11 = TAG_LEARN_MAX_P
                self.p01 = self.p02 = self.p12 = 0.0
            Serial.printf("[Pose] Loc sweep %s: x=%.0f y=%.0f yaw=%.1fdeg Pyaw=%.5f "
                          "resid=%.1fmm beams=%d tag=%d accum=%.0fdeg\n",
                          "CONVERGED" if converged else "done-no-fix", self.x, self.y,
                          math.degrees(self.yaw), self.p22, self.last_scan_mean_resid,
                          self.last_scan_beams, int(self.sweep_tag_seen),
                          math.degrees(self.sweep_accum))
            if self.on_sweep_done is not None:
                self.on_sweep_done(converged)
        elif self.motion is not None:
            self.motion.set_command_vec(0.0, 0.0, SWEEP_ROT_SPEED)

    def _publish(self) -> None:
        bus = self.bus
        if bus is None:
            return
        if self.fixes.h13:  # fix h13: get -> modify -> update in one section
            bus.rmw_updates = True
            bus.update(Pose2D(self.x, self.y, self.yaw))
        else:
            p = bus.get()  # a read-modify-write over two critical sections (H13)
            p.x_mm, p.y_mm, p.yaw_rad = self.x, self.y, self.yaw
            bus.update(p)
        self.stats.publish_ms.append(millis())
