"""LidarProjector (svc-lidar-pose.md section 4) and the seed's scan/map pass in net_tx."""

from __future__ import annotations

import math

import pytest

from services.core.odometry_lib import Pose2D
from services.drivers.lidar_lib import LidarLib
from services.lidar_projector import LidarProjector
from services.lidar_service import AZIMUTH, MOUNT_CALIB
from services.net.ws_packets import MapDeltaPacket, MapFullPacket, Scan3DPacket, decode_robot_binary
from services.occupancy_map import OccupancyMap
from services.scan_telemetry import ScanTelemetry
from tests.services.kernel_call import in_kernel


class FakeLidar:
    def __init__(self, grid: list[int], ok: bool = True) -> None:
        self.lib = LidarLib()
        self.lib.set_calibration(*MOUNT_CALIB)
        self.lib.set_azimuth_straightening(*AZIMUTH)
        self.grid, self.ok = grid, ok

    def get_grid(self, out: list[int]) -> bool:
        out[:64] = self.grid
        return self.ok


class FakeBus:
    def __init__(self, x: float, y: float, yaw: float) -> None:
        self.p = Pose2D(x, y, yaw)

    def get(self) -> Pose2D:
        return Pose2D(self.p.x_mm, self.p.y_mm, self.p.yaw_rad)


class FakeWS:
    def __init__(self) -> None:
        self.sent: list[bytes] = []

    def send_binary(self, frame: bytes | None) -> bool:
        assert frame is not None
        self.sent.append(frame)
        return True


def test_row3_only_offsets_rotated_by_yaw_and_range_window():
    in_kernel(_row3_only)


def _row3_only() -> bool:
    grid = [1000] * 64
    grid[24 + 0] = 49     # too near
    grid[24 + 7] = 2501   # too far
    lidar = FakeLidar(grid)
    yaw = math.radians(30)
    proj = LidarProjector(lidar, FakeBus(100.0, 200.0, yaw))
    xw, yw, zw = [7.0] * 32, [7.0] * 32, [7.0] * 32
    mask = [0]
    assert proj.compute_world_points32(xw, yw, zw, mask)
    assert mask[0] == sum(1 << (24 + c) for c in range(1, 7))
    assert xw[:24] == [7.0] * 24  # indices 0..23 are never written
    assert (xw[24], yw[24], zw[24]) == (0.0, 0.0, 0.0) and xw[31] == 0.0
    th = math.radians(3.75)  # theta(3) with fov 60
    a = math.radians(-1.875)  # alpha(3) with F_eff 30
    sx, sy = 1000 * math.cos(th) * math.cos(a), 1000 * math.cos(th) * math.sin(a)
    ex = 100 + 40 * math.cos(yaw) + math.cos(yaw) * sx - math.sin(yaw) * sy
    ey = 200 + 40 * math.sin(yaw) + math.sin(yaw) * sx + math.cos(yaw) * sy
    assert xw[27] == pytest.approx(ex) and yw[27] == pytest.approx(ey)
    assert zw[27] == pytest.approx(50 + 1000 * math.sin(th))
    return True


def test_no_grid_clears_the_mask():
    in_kernel(_no_grid)


def _no_grid() -> bool:
    proj = LidarProjector(FakeLidar([1000] * 64, ok=False), FakeBus(0, 0, 0))
    mask = [123]
    assert not proj.compute_world_points32([0.0] * 32, [0.0] * 32, [0.0] * 32, mask)
    assert mask[0] == 0
    return True


def test_scan_pass_sends_scan_full_map_then_deltas():
    in_kernel(_scan_pass)


def _scan_pass() -> bool:
    grid = [0] * 64
    grid[24:32] = [500] * 8
    bus = FakeBus(250.0, 170.0, 0.0)
    st = ScanTelemetry(LidarProjector(FakeLidar(grid), bus), OccupancyMap(), bus)
    ws = FakeWS()
    st.run_pass(ws, 1000)
    kinds = [type(decode_robot_binary(f)) for f in ws.sent]
    assert kinds == [Scan3DPacket, MapFullPacket]  # the first pass recentres: full map
    scan = decode_robot_binary(ws.sent[0])
    assert len(scan.points) == 8 and scan.t_ms == 1000 and scan.seq == 0
    full = decode_robot_binary(ws.sent[1])
    assert (full.header.origin_x_mm, full.header.origin_y_mm) == (250 - 1600, 170 - 1600)
    hits = {(i // 64, i % 64): v for i, v in enumerate(full.cells) if v}
    assert full.header.cell_mm == 50 and sum(hits.values()) == 8 * 5  # +5 per end cell
    st.run_pass(ws, 1200)
    delta = decode_robot_binary(ws.sent[-1])
    assert isinstance(delta, MapDeltaPacket) and delta.header.seq == 1
    # the same hits again: only the end cells change, each by +5 per ray
    assert {(r, c): v for r, c, v in delta.changes} == {rc: 2 * v for rc, v in hits.items()}
    ws.sent.clear()
    st.run_pass(ws, 1400)
    assert len(ws.sent) == 2  # scan + delta: hits rise to 15
    return True


def test_nan_pose_pass_runs_on_with_the_chips_casts():
    in_kernel(_nan_pass)


def _nan_pass() -> bool:
    grid = [0] * 64
    grid[24:32] = [500] * 8
    bus = FakeBus(250.0, 170.0, 0.0)
    om = OccupancyMap()
    st = ScanTelemetry(LidarProjector(FakeLidar(grid), bus), om, bus)
    ws = FakeWS()
    st.run_pass(ws, 1000)
    bus.p = Pose2D(math.nan, math.nan, 0.0)  # a diverged EKF
    ws.sent.clear()
    st.run_pass(ws, 1200)
    full = decode_robot_binary(ws.sent[-1])
    # recenter: the robot's cell is (INT32_MAX, INT32_MAX), outside the margins; the new origin
    # is (int32_t)NaN - 1600 and every cell shifts out of the grid
    assert isinstance(full, MapFullPacket)
    assert (full.header.origin_x_mm, full.header.origin_y_mm) == (0x7FFFFFFF - 1600,) * 2
    assert not any(full.cells) and math.isnan(full.header.robot_x_mm)
    return True
