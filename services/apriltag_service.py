"""AprilTagService: tag detection on the camera frames, its geometry, smoothing, callback, packet.

svc-vision.md section 5 (AprilTagService.cpp). A CV consumer of CameraService (grayscale QQVGA);
`on_frame` runs on `cam` (core 0, priority 1): the detector (ArucoLite's role, see
services/drivers/aruco_lite.py) on the whole 160x120 frame, the once-a-second statistics line,
up to 4 hits of the first 8 detections (edges of at least 3 px), the pinhole range from the
vertical edges, the tag-face yaw from the edge ratio, per-id smoothing for ids 0..15, then the
TagCallback with the hits (or with none), the 0x4154 packet at most every 200 ms, and `seq`.
Intrinsics are fixed for 160x120: principal point (80, 60), f = 80 / tan(fov_h / 2) for both axes.

The detector pointer is plain shared data between the caller of setConsumer (allocation in
`on_activate`, free in `on_deactivate`) and `cam` (`on_frame`), with no synchronisation (H1):
a free while a frame is being processed is reported as a use-after-free finding.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from emu.arduino import Serial, micros, millis
from emu.freertos import cpu_us
from emu.kernel import current_kernel
from emu.shared import Shared
from services.costs import COSTS
from services.drivers.aruco_lite import ArucoLite, Marker
from services.net.ws_packets import AprilTagHit, AprilTagsPacket

PRINCIPAL_X, PRINCIPAL_Y = 80.0, 60.0
DEFAULT_TAG_SIZE_MM = 50.0
DEFAULT_FOV_H_DEG = 66.0
MAX_HITS = 4
MAX_DETECTIONS = 8
MIN_EDGE_SQ = 9.0
RANGE_FALLBACK_MM = 9999.0
EDGE_VALID_PX = 0.5
VMEAN_VALID_PX = 1.0
WS_MIN_INTERVAL_MS = 200
SNAPSHOT_INTERVAL_MS = 2000
STATS_INTERVAL_MS = 1000
SMOOTH_IDS = 16
ALPHA_AZ, ALPHA_DIST, ALPHA_YAW = 0.35, 0.80, 0.12
YAW_GATE_DEG = 45.0
RESET_GAP_MS = 2000


@dataclass(frozen=True)
class TagHit:
    """One accepted tag: id, centre (px), bearing/elevation (deg, +right/+up), range, face yaw."""

    id: int
    cx_px: float
    cy_px: float
    az_deg: float
    el_deg: float
    dist_mm: float
    tag_yaw_deg: float


@dataclass
class _Smooth:
    az: float = 0.0
    dist: float = 0.0
    yaw: float = 0.0
    last_ms: int = 0
    valid: bool = False


@dataclass
class AprilTagStats:
    """Test-side counters (not firmware state)."""

    frames: int = 0
    frames_with_hits: int = 0
    packets: int = 0
    hits_by_id: dict[int, int] = field(default_factory=dict)
    use_after_free: int = 0


def tag_geometry(corners: tuple[tuple[float, float], ...], f: float,
                 tag_size_mm: float) -> tuple[float, float, float, float, float, float] | None:
    """(cx, cy, az, el, dist, yaw) of a marker (section 5.5); None if an edge is under 3 px."""
    tl, tr, br, bl = corners
    for a, b in ((tl, tr), (tr, br), (br, bl), (bl, tl)):
        if (a[0] - b[0]) ** 2 + (a[1] - b[1]) ** 2 < MIN_EDGE_SQ:
            return None
    cx = (tl[0] + tr[0] + br[0] + bl[0]) / 4
    cy = (tl[1] + tr[1] + br[1] + bl[1]) / 4
    az = math.degrees(math.atan2(cx - PRINCIPAL_X, f))
    el = math.degrees(math.atan2(-(cy - PRINCIPAL_Y), f))
    left, right = math.dist(tl, bl), math.dist(tr, br)
    top, bottom = math.dist(tl, tr), math.dist(br, bl)
    g = math.sqrt(left * right) if left > EDGE_VALID_PX and right > EDGE_VALID_PX else 0.0
    dist = f * tag_size_mm / g if g > EDGE_VALID_PX else RANGE_FALLBACK_MM
    vmean = (left + right) / 2
    c = min(1.0, ((top + bottom) / 2) / vmean) if vmean > VMEAN_VALID_PX else 1.0
    yaw = (1.0 if right >= left else -1.0) * math.degrees(math.acos(c))
    return cx, cy, az, el, dist, yaw


class AprilTagService:
    """The AprilTag CV consumer (AprilTagService.h)."""

    def __init__(self) -> None:
        self.ws: Any = None
        self.tag_size_mm = DEFAULT_TAG_SIZE_MM
        self.fov_h_deg = DEFAULT_FOV_H_DEG
        self.f = PRINCIPAL_X / math.tan(math.radians(DEFAULT_FOV_H_DEG) / 2)
        self.detector_: Shared[ArucoLite | None] = Shared("AprilTagService.detector_", None)
        self.callback: Callable[[int, list[TagHit]], None] | None = None
        self.smooth = [_Smooth() for _ in range(SMOOTH_IDS)]
        self.seq = 0
        self.frames = 0
        self.detect_frames = 0
        self.last_log_ms = 0
        self.last_process_us = 0
        self.last_sent_ms = 0  # function-local static in the firmware: process-wide, starts 0
        self.last_snapshot_ms = 0
        self.stats = AprilTagStats()

    def begin(self, ws: Any, tag_size_mm: float = DEFAULT_TAG_SIZE_MM,
              fov_h_deg: float = DEFAULT_FOV_H_DEG) -> None:
        """Store the WebSocket, tag size and horizontal FOV (main.cpp passes 37.5 mm, 66)."""
        self.ws = ws
        self.tag_size_mm = tag_size_mm
        self.fov_h_deg = fov_h_deg
        self.f = PRINCIPAL_X / math.tan(math.radians(fov_h_deg) / 2)

    def set_callback(self, cb: Callable[[int, list[TagHit]], None] | None) -> None:
        """The TagCallback (n, hits), called on `cam` for every processed frame."""
        self.callback = cb

    def camera_mode(self) -> tuple[str, str]:
        """Grayscale QQVGA (the default mode)."""
        return ("GRAYSCALE", "QQVGA")

    # ---- lifecycle (in the caller of setConsumer) -----------------------------------------
    def on_activate(self) -> None:
        """Allocate the detector if absent; clear smoothing, seq and the frame counters."""
        if self.detector_.get() is None:
            self.detector_.set(ArucoLite())
            Serial.println("[ArUco] detector allocated in PSRAM")
        self.smooth = [_Smooth() for _ in range(SMOOTH_IDS)]
        self.seq = 0
        self.frames = 0
        self.detect_frames = 0

    def on_deactivate(self) -> None:
        """Destroy and free the detector."""
        det = self.detector_.get()
        if det is not None:
            det.free()
            self.detector_.set(None)
            Serial.println("[ArUco] detector freed")

    # ---- per frame (cam, core 0) ----------------------------------------------------------
    def on_frame(self, fb: Any) -> None:
        """Detect, log, build hits, call back, send at most every 200 ms."""
        det = self.detector_.get()
        if det is None:
            return
        frame_ms = millis()
        t0 = micros()
        c = COSTS["apriltag.detect"]
        cpu_us(c.us, c.jitter_us)  # the detector runs over the whole frame
        if det._det is None:  # freed by onDeactivate while this frame was in progress (H1)
            self.stats.use_after_free += 1
            current_kernel().report(
                "use-after-free", "AprilTagService::onFrame is using the ArucoLite detector "
                "that onDeactivate freed meanwhile (CameraService::setConsumer pointer swap, "
                "firmware-locking.md H1)", severity="error")
            return
        markers = det.detect(fb.buf, fb.width, fb.height)
        per = COSTS["apriltag.per_marker"]
        if markers:
            cpu_us(per.us * len(markers), per.jitter_us)
        self.frames += 1
        st = self.stats
        st.frames += 1
        hits = self._hits(markers, frame_ms)
        if hits:
            self.detect_frames += 1
        self.last_process_us = micros() - t0
        now = millis()
        if now - self.last_log_ms >= STATS_INTERVAL_MS:
            secs = (now - self.last_log_ms) / 1000.0
            Serial.printf("[ArUco] %.1f fps  detect=%.1f fps  process=%d us\n",  # %lu in C
                          self.frames / secs, self.detect_frames / secs, self.last_process_us)
            self.last_log_ms = now
            self.frames = 0
            self.detect_frames = 0
        cb = self.callback
        if hits:
            st.frames_with_hits += 1
            for h in hits:
                st.hits_by_id[h.id] = st.hits_by_id.get(h.id, 0) + 1
            if cb is not None:
                cb(len(hits), hits)
            if frame_ms - self.last_sent_ms >= WS_MIN_INTERVAL_MS:
                self._send(frame_ms, hits)
                self.last_sent_ms = frame_ms
            if frame_ms - self.last_snapshot_ms >= SNAPSHOT_INTERVAL_MS:
                self.last_snapshot_ms = frame_ms  # the snapshot timer: nothing is sent
            self.seq = (self.seq + 1) & 0xFFFFFFFF
        elif cb is not None:
            cb(0, [])

    def _hits(self, markers: list[Marker], now: int) -> list[TagHit]:
        out: list[TagHit] = []
        for m in markers[:MAX_DETECTIONS]:
            if len(out) >= MAX_HITS:
                break
            geo = tag_geometry(m.corners, self.f, self.tag_size_mm)
            if geo is None:
                continue
            cx, cy, az, el, dist, yaw = geo
            if m.id < SMOOTH_IDS:
                az, dist, yaw = self._smooth(m.id, az, dist, yaw, now)
            out.append(TagHit(m.id, cx, cy, az, el, dist, yaw))
        return out

    def _smooth(self, tag_id: int, az: float, dist: float, yaw: float,
                now: int) -> tuple[float, float, float]:
        s = self.smooth[tag_id]
        if not s.valid or now - s.last_ms > RESET_GAP_MS:
            s.az, s.dist, s.yaw, s.valid = az, dist, yaw, True
        else:
            s.az += ALPHA_AZ * (az - s.az)
            s.dist += ALPHA_DIST * (dist - s.dist)
            if abs(yaw - s.yaw) < YAW_GATE_DEG:
                s.yaw += ALPHA_YAW * (yaw - s.yaw)
        s.last_ms = now
        return s.az, s.dist, s.yaw

    def _send(self, frame_ms: int, hits: list[TagHit]) -> None:
        ws = self.ws
        if ws is None:
            return
        pkt = AprilTagsPacket(self.seq, frame_ms, tuple(
            AprilTagHit(h.id, h.cx_px, h.cy_px, h.az_deg, h.el_deg, h.dist_mm) for h in hits))
        frame = pkt.pack()
        if frame is not None and ws.send_binary(frame):
            self.stats.packets += 1
