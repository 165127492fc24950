"""AprilTagService (svc-vision.md section 5): constants, geometry, smoothing, frames to hits."""

from __future__ import annotations

import math
from dataclasses import dataclass

import pytest

from services.apriltag_service import (
    ALPHA_AZ,
    ALPHA_DIST,
    ALPHA_YAW,
    RESET_GAP_MS,
    WS_MIN_INTERVAL_MS,
    AprilTagService,
    TagHit,
    tag_geometry,
)
from services.net.ws_packets import AprilTagsPacket
from tests.services.kernel_call import in_kernel
from world.world import World

F = 80 / math.tan(math.radians(33))


def square(cx: float, cy: float, side: float, right_scale: float = 1.0) -> tuple:
    h, hr = side / 2, side * right_scale / 2
    return ((cx - h, cy - h), (cx + h, cy - hr), (cx + h, cy + hr), (cx - h, cy + h))


def test_intrinsics_and_face_on_geometry():
    at = AprilTagService()
    at.begin(None, 37.5, 66.0)
    assert at.f == pytest.approx(123.19, abs=0.01) and at.f == pytest.approx(F)
    cx, cy, az, el, dist, yaw = tag_geometry(square(80, 60, 15.4), F, 37.5)
    assert (cx, cy, az, el, yaw) == pytest.approx((80, 60, 0, 0, 0))
    assert dist == pytest.approx(F * 37.5 / 15.4) and 295 < dist < 305
    _, _, az, el, _, _ = tag_geometry(square(100, 40, 15.4), F, 37.5)
    assert az == pytest.approx(math.degrees(math.atan2(20, F)))  # right of centre: positive
    assert el == pytest.approx(math.degrees(math.atan2(20, F)))  # above centre: positive
    q = square(80, 60, 15.4, right_scale=1.2)
    *_, yaw = tag_geometry(q, F, 37.5)
    tl, tr, br, bl = q
    c = min(1.0, ((math.dist(tl, tr) + math.dist(br, bl)) / 2) / ((15.4 + 15.4 * 1.2) / 2))
    assert yaw == pytest.approx(math.degrees(math.acos(c)))  # right edge longer: positive
    assert tag_geometry(square(80, 60, 2.9), F, 37.5) is None  # an edge under 3 px


def test_per_id_smoothing_gate_and_reset():
    at = AprilTagService()
    assert at._smooth(3, 10.0, 300.0, 5.0, 1000) == (10.0, 300.0, 5.0)
    az, dist, yaw = at._smooth(3, 20.0, 200.0, 15.0, 1100)
    assert az == pytest.approx(10 + ALPHA_AZ * 10) and dist == pytest.approx(300 - ALPHA_DIST * 100)
    assert yaw == pytest.approx(5 + ALPHA_YAW * 10)
    assert at._smooth(3, az, dist, yaw + 60.0, 1200)[2] == pytest.approx(yaw)  # >= 45: ignored
    assert at._smooth(3, -40.0, 900.0, -20.0, 1200 + RESET_GAP_MS + 1) == (-40.0, 900.0, -20.0)


@dataclass
class FB:
    buf: bytes
    width: int = 160
    height: int = 120


class WS:
    def __init__(self) -> None:
        self.sent: list[bytes] = []

    def send_binary(self, frame: bytes) -> bool:
        self.sent.append(frame)
        return True


def test_frames_give_callbacks_hits_and_rate_limited_packets():
    w = World.from_default()  # robot at (150, 177.5) facing +x: tags 2 and 3 ahead
    fb = FB(w.camera_frame().tobytes())
    ws = WS()
    calls: list[tuple[int, list[TagHit]]] = []

    def body() -> AprilTagService:
        from emu.freertos import vTaskDelay
        at = AprilTagService()
        at.begin(ws, 37.5, 66.0)
        at.set_callback(lambda n, hits: calls.append((n, list(hits))))
        at.on_activate()
        for _ in range(10):
            at.on_frame(fb)
            vTaskDelay(66)
        at.on_frame(FB(bytes(160 * 120)))  # a blank frame: callback with none
        return at
    at = in_kernel(body)
    assert [n for n, _ in calls] == [2] * 10 + [0]
    hits = {h.id: h for h in calls[0][1]}
    assert set(hits) == {2, 3}
    assert hits[2].az_deg < 0 < hits[3].az_deg  # tag 2 (y = 2H/3) is left of the robot
    for h in hits.values():
        true = math.hypot(555 - 205, h.id == 2 and 236.7 - 177.5 or 177.5 - 118.3)
        assert h.dist_mm == pytest.approx(true, rel=0.1)  # from the camera, 55 mm ahead
    pkts = [AprilTagsPacket.unpack(f) for f in ws.sent]
    gaps = [b.t_ms - a.t_ms for a, b in zip(pkts, pkts[1:], strict=False)]
    assert len(pkts) >= 2 and min(gaps) >= WS_MIN_INTERVAL_MS
    assert pkts[0].t_ms >= WS_MIN_INTERVAL_MS  # lastSentMs starts at 0
    assert pkts[1].seq - pkts[0].seq > 1  # seq counts frames with hits, not packets
    assert at.seq == 10 and at.stats.frames == 11
