"""PoseService's EKF (svc-lidar-pose.md section 6) against hand-computed steps."""

from __future__ import annotations

import math
from dataclasses import dataclass

import pytest

from emu.arduino import millis
from emu.freertos import vTaskDelay
from services.drivers.lidar_lib import LidarLib
from services.lidar_service import AZIMUTH, MOUNT_CALIB
from services.pose_service import (
    ARENA_LAYOUT,
    P_INIT,
    TASK_CORE,
    TASK_NAME,
    TASK_PRIO,
    TASK_STACK,
    PoseService,
    wrap_pi,
)
from tests.services.kernel_call import in_kernel

W, H = 555.0, 355.0


@dataclass
class Hit:
    id: int
    az_deg: float
    dist_mm: float
    tag_yaw_deg: float = 0.0


class FakeOdom:
    def __init__(self) -> None:
        self.corrections: list[float] = []
        self.recals = 0

    def correct_yaw_rad(self, yaw: float) -> None:
        self.corrections.append(yaw)

    def recalibrate_bias(self) -> bool:
        self.recals += 1
        return True


class FakeLidar:
    def __init__(self, grid: list[int]) -> None:
        self.lib = LidarLib()
        self.lib.set_calibration(*MOUNT_CALIB)
        self.lib.set_azimuth_straightening(*AZIMUTH)
        self.grid, self.gen = grid, 1

    def generation(self) -> int:
        return self.gen

    def get_grid(self, out: list[int]) -> bool:
        out[:64] = self.grid
        return True


def P(ps: PoseService) -> tuple[float, ...]:
    return (ps.p00, ps.p01, ps.p02, ps.p11, ps.p12, ps.p22)


def test_task_constants_and_initial_state():
    assert (TASK_NAME, TASK_STACK, TASK_PRIO, TASK_CORE) == ("pose", 4096, 2, 1)
    ps = PoseService()
    assert (ps.x, ps.y, ps.yaw) == (0.0, 0.0, 0.0) and P(ps) == P_INIT
    assert P_INIT == (200000.0, 0.0, 0.0, 200000.0, 0.0, 1.0)
    ps.reset_pose()
    assert P(ps) == (400.0, 0.0, 0.0, 400.0, 0.0, 1.0)
    assert ps.last_scan_gen == 0xFFFFFFFF


def test_predict_adds_noise_and_the_partial_jacobian():
    ps = PoseService()
    ps.predict(0, 0, 0, 40.0, 0.00002)
    assert P(ps) == pytest.approx((200040.0, 0, 0, 200040.0, 0, 1.00002))
    ps.p01, ps.p02, ps.p12, ps.p22 = 3.0, 0.1, 0.2, 0.5
    ps.yaw = 3.0
    ps.predict(10.0, 5.0, 0.5, 0.0, 0.0)
    assert ps.p01 == pytest.approx(3 + 10 * 0.1 - 5 * 0.2 - 5 * 10 * 0.5)  # -22, old p02/p12
    assert ps.p02 == pytest.approx(0.1 - 5 * 0.5) and ps.p12 == pytest.approx(0.2 + 10 * 0.5)
    assert ps.p00 == pytest.approx(200040.0)  # no -2dy p02 + dy^2 p22 term
    assert (ps.x, ps.y) == (10.0, 5.0) and ps.yaw == pytest.approx(3.5 - 2 * math.pi)


def test_scalar_updates_by_hand():
    ps = PoseService()
    ps.update(0, 0, 1, 0.3, 0.005)  # yaw: S = 1.005, K = 1/1.005
    assert ps.yaw == pytest.approx(0.3 / 1.005)
    assert ps.p22 == pytest.approx(1 - 1 / 1.005) and ps.p00 == 200000.0
    ps = PoseService()
    ps.p00, ps.p01, ps.p11 = 400.0, 10.0, 400.0
    ps.update(1, 0, 0, 100.0, 200.0)  # PH = (400, 10, 0), S = 600
    assert (ps.x, ps.y) == pytest.approx((400 / 600 * 100, 10 / 600 * 100))
    assert ps.p00 == pytest.approx(400 - 400 * 400 / 600)
    assert ps.p01 == pytest.approx(10 - 400 * 10 / 600)
    assert ps.p11 == pytest.approx(400 - 10 * 10 / 600)
    ps.p00 = 1.5
    ps.update(1, 0, 0, 1.0, 1e-4)
    assert ps.p00 == 1.0  # floor
    before = (ps.x, P(ps))
    ps.update(0, 0, 0, 5.0, 0.0)  # S = 0 < 1e-9: no change
    assert (ps.x, P(ps)) == before
    ps.yaw = 3.0
    ps.update(0, 0, 1, 1.0, 1e-6)
    assert ps.yaw > math.pi  # not wrapped here; the next predict wraps it


def test_ray_cast_walls_and_horizon():
    ps = PoseService()
    ps.arena_w_, ps.arena_h_ = W, H
    assert ps.ray_cast(100, 100, 0.0) == (pytest.approx(455.0), True)
    assert ps.ray_cast(100, 100, math.pi / 2) == (pytest.approx(255.0), False)
    assert ps.ray_cast(100, 100, math.pi) == (pytest.approx(100.0), True)
    assert ps.ray_cast(100, 100, -math.pi / 2) == (pytest.approx(100.0), False)
    assert ps.ray_cast(100, 100, math.pi / 4) == (pytest.approx(255 * math.sqrt(2)), False)
    ps.arena_w_ = 10000.0
    r, _ = ps.ray_cast(100, 177.5, 0.0)
    assert math.isnan(r)


def test_arena_layout_and_tag_filter():
    def body() -> tuple:
        ps = PoseService()
        ps.apply_arena_layout(W, H, 33.5)
        tags = [ps._tag(i) for i in range(16)]
        ps.on_april_tags(5, [Hit(1, 0, 300), Hit(20, 0, 300), Hit(2, 0, 49), Hit(3, 1, 200),
                             Hit(4, 2, 100)])
        first = ps.pending_.peek()
        ps.on_april_tags(0, [])
        kept = ps.pending_.peek()
        return ps.known_count, tags, first, kept
    n, tags, first, kept = in_kernel(body)
    assert n == 8
    for tag_id, fx, fy, face in ARENA_LAYOUT:
        e = tags[tag_id]
        assert e.known and (e.x, e.y) == pytest.approx((fx * W, fy * H))
        assert e.face_rad == pytest.approx(math.radians(face))
    assert not tags[8].known
    assert [o.id for o in first] == [1, 3, 4]  # id < 16 and dist >= 50, at most 4
    assert kept == first  # n = 0 leaves the pending set unchanged


def test_one_cycle_with_a_face_on_tag_by_hand():
    odom = FakeOdom()

    def body() -> PoseService:
        ps = PoseService()
        ps.odom = odom
        ps.apply_arena_layout(W, H)
        ps.prev_ms = millis() - 20
        ps.on_april_tags(1, [Hit(2, 0.0, 300.0, 0.0)])  # tag 2 at (W, 2H/3), face 180 deg
        ps.run_cycle()
        return ps
    ps = in_kernel(body)
    p00 = 200000 + 2000 * 0.02
    p22 = 1 + 0.001 * 0.02
    p22 = p22 - p22 * p22 / (p22 + 0.005)  # face-yaw: z = wrap(pi + 0 - pi) = 0, nu = 0
    assert ps.yaw == pytest.approx(0.0) and ps.p22 == pytest.approx(p22)
    assert odom.corrections == [pytest.approx(0.0)]
    r = 200 + 0.002 * 300 ** 2
    zx, zy = W - 300.0, 2 * H / 3
    assert ps.x == pytest.approx(p00 / (p00 + r) * zx)
    assert ps.y == pytest.approx(p00 / (p00 + r) * zy)
    assert ps.pending_.peek() == ()  # taken and cleared
    assert ps.stats.yaw_updates == 1 and ps.stats.pos_updates == 1


def test_tag_fixes_outside_the_arena_gate_and_steep_faces_are_skipped():
    def body() -> PoseService:
        ps = PoseService()
        ps.apply_arena_layout(W, H)
        ps.prev_ms = millis() - 20
        ps.on_april_tags(2, [Hit(6, 0.0, 800.0, 0.0),  # tag 6 at x=0: fix x = -800: gated
                             Hit(3, 0.0, 300.0, 70.0)])  # |tag_yaw| >= 65: both passes skip
        ps.run_cycle()
        return ps
    ps = in_kernel(body)
    assert ps.stats.pos_updates == 0 and ps.stats.yaw_updates == 1  # only tag 6's face


def test_face_yaw_reset_rule_logs_and_widens_p22():
    def body() -> tuple:
        ps = PoseService()
        ps.apply_arena_layout(W, H)
        ps.p22 = 0.005
        ps.yaw = 1.0  # tag 2 says yaw 0: innovation -1 rad > 0.52 with p22 < 0.01
        ps.prev_ms = millis() - 20
        ps.on_april_tags(1, [Hit(2, 0.0, 300.0, 0.0)])
        ps.run_cycle()
        from emu.kernel import current_kernel
        return ps, list(current_kernel().log)
    ps, log = in_kernel(body)
    assert "[Pose] face-yaw reset: tag2 innov=-57.3deg" in log
    p22 = 0.5
    assert ps.p22 == pytest.approx(p22 - p22 * p22 / (p22 + 0.005))
    assert ps.yaw == pytest.approx(1.0 - 1.0 * p22 / (p22 + 0.005))


def test_scan_to_map_one_beam_by_hand_and_generation_gate():
    grid = [0] * 64
    lib = FakeLidar(grid).lib
    th, alpha = lib.elevation_rad(3), lib.azimuth_rad(3)
    beta = alpha  # yaw 0, yaw_off 0
    x, y = 100.0, 177.5
    re = (W - x) / math.cos(beta)
    rm = round((re + 20.0) / math.cos(th))
    grid[3 * 8 + 3] = rm
    lidar = FakeLidar(grid)
    ps = PoseService()
    ps.arena_w_, ps.arena_h_ = W, H
    ps.lidar = lidar
    ps.x, ps.y = x, y
    ps.p00, ps.p01, ps.p02, ps.p11, ps.p12, ps.p22 = 1000.0, 0.0, 0.0, 1000.0, 0.0, 0.05
    in_kernel(lambda: ps._scan_match() or True)
    nu = rm * math.cos(th) - re
    cb, sb = math.cos(beta), math.sin(beta)
    h = (-1 / cb, 0.0, -re * sb / cb)  # |cos beta| >= 0.5: the firmware's (wrong-sign) yaw term
    pdiag = (1000.0, 1000.0, 0.05)
    ph = [pdiag[i] * h[i] for i in range(3)]
    s = sum(h[i] * ph[i] for i in range(3)) + 1600 + 0.003 * rm * rm
    assert ps.x == pytest.approx(x + ph[0] / s * nu)
    assert ps.yaw == pytest.approx(ph[2] / s * nu)
    assert ps.last_scan_beams == 1 and ps.last_scan_mean_resid == pytest.approx(abs(nu))
    assert ps.last_scan_gen == 1
    before = ps.x
    in_kernel(lambda: ps._scan_match() or True)  # same generation: not processed twice
    assert ps.x == before
    ps.p22 = 0.2
    lidar.gen = 2
    in_kernel(lambda: ps._scan_match() or True)  # p22 > 0.1: no scan matching at all
    assert ps.last_scan_gen == 1


def test_soft_walls_pull_back_inside():
    ps = PoseService()
    ps.arena_w_, ps.arena_h_ = W, H
    ps.x, ps.y = -50.0, 400.0
    ps.p00 = ps.p11 = 100.0
    ps._soft_walls()
    assert ps.x == pytest.approx(-50 + 0.5 * 50) and ps.y == pytest.approx(400 - 0.5 * 45)
    assert ps.stats.wall_updates == 2


def test_bias_recalibration_after_5_s_of_tight_covariance():
    odom = FakeOdom()

    def body() -> int:
        ps = PoseService()
        ps.odom = odom
        ps.prev_ms = millis()
        for _ in range(300):  # 6 s of cycles, covariance held tight
            vTaskDelay(20)
            ps.p00 = ps.p11 = 100.0
            ps.p22 = 0.001
            ps.run_cycle()
        return ps.recal_start_ms
    in_kernel(body)
    assert odom.recals == 1


def test_sweep_ends_without_fix_after_a_full_turn():
    class Motion:
        def __init__(self) -> None:
            self.cmds: list[tuple] = []

        def set_command_vec(self, *v: float) -> None:
            self.cmds.append(v)

    m = Motion()
    ps = PoseService()
    ps.motion = m
    done: list[bool] = []
    ps.on_sweep_done = done.append

    def body() -> bool:
        ps.start_loc_sweep()
        for i in range(1, 40):
            ps.yaw = wrap_pi(0.2 * i)
            ps._sweep()
            if not ps.sweep_active_:
                break
        return True
    in_kernel(body)
    assert done == [False] and m.cmds[-1] == (0.0, 0.0, 0.0) and m.cmds[0] == (0, 0, 0.12)
    assert ps.p00 == ps.p11 == 200000.0 and ps.p01 == ps.p02 == ps.p12 == 0.0
