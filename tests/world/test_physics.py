"""Stepping, collisions, IMU truth and the free-space shortcut of the integrator."""

from __future__ import annotations

import math
import time

import numpy as np
import pymunk
import pytest

import world.integrator as integrator
from tests.world.helpers import EXACT_DRIVE, drive_for, make_world
from world import World, default_scenario
from world.drive import mix
from world.world import GRAVITY_M_S2


def _footprint(w: World) -> np.ndarray:
    """World coordinates of every vertex of the robot's shapes at the true pose."""
    p = w.pose()
    c, s = math.cos(p.yaw_rad), math.sin(p.yaw_rad)
    verts = [v for shape in w.body.shapes if isinstance(shape, pymunk.Poly)
             for v in shape.get_vertices()]
    return np.array([(p.x_mm + c * v.x - s * v.y, p.y_mm + s * v.x + c * v.y) for v in verts])


def test_fixed_steps_in_integer_nanoseconds() -> None:
    w = make_world()
    w.advance_to(1_500_000)
    assert w.now_ns == 1_000_000
    w.advance_to(999)  # the past: nothing
    assert w.now_ns == 1_000_000
    w = make_world("[physics]\nstep_ms = 0.5")
    w.advance_to(1_700_000)
    assert w.now_ns == 1_500_000 and isinstance(w.now_ns, int)


def test_rest_is_skipped_cheaply() -> None:
    w = make_world()
    start = time.perf_counter()
    w.advance_to(3600 * 10**9)  # an hour of standing still
    assert time.perf_counter() - start < 0.05
    assert w.now_ns == 3600 * 10**9
    assert (w.pose().x_mm, w.pose().y_mm) == (2000.0, 2000.0)


@pytest.mark.parametrize("cmd", [(1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (-1.0, 0.0, 0.0),
                                 (0.7, -0.7, 0.3)])
def test_walls_stop_the_robot(cmd: tuple[float, float, float]) -> None:
    w = World(default_scenario())
    drive_for(w, *cmd, seconds=3.0)
    pts = _footprint(w)
    slop = 1.0
    assert pts[:, 0].min() >= -slop and pts[:, 0].max() <= 555 + slop
    assert pts[:, 1].min() >= -slop and pts[:, 1].max() <= 355 + slop
    assert min(pts[:, 0].min(), 555 - pts[:, 0].max(), pts[:, 1].min(),
               355 - pts[:, 1].max()) < 2.0  # it did reach a wall


def test_box_obstacle_stops_the_robot() -> None:
    w = make_world(EXACT_DRIVE, '[[obstacles]]\nkind = "box"\nx_mm = 2300\ny_mm = 2000\n'
                   'width_mm = 40\ndepth_mm = 200\nheight_mm = 80')
    drive_for(w, 1.0, 0.0, 0.0, seconds=2.0)
    assert w.pose().x_mm == pytest.approx(2280 - 78.3, abs=1.5)  # wheel corners touch the face
    assert w.velocity().forward_mm_s == pytest.approx(0.0, abs=1.0)


def test_cylinder_obstacle_stops_the_robot() -> None:
    w = make_world(EXACT_DRIVE, '[[obstacles]]\nkind = "cylinder"\nx_mm = 2300\ny_mm = 2000\n'
                   'radius_mm = 30')
    drive_for(w, 1.0, 0.0, 0.0, seconds=2.0)
    pts = _footprint(w)
    # the collision outline is the hull of chassis and wheels: flat at the wheels' front (78.3)
    assert w.pose().x_mm == pytest.approx(2300 - 30 - 78.3, abs=0.5)
    assert np.hypot(pts[:, 0] - 2300, pts[:, 1] - 2000).min() >= 30 - 1.0


def test_free_space_shortcut_matches_pymunk(monkeypatch: pytest.MonkeyPatch) -> None:
    """The kinematic path in free space follows the same trajectory as pymunk stepping."""
    def run() -> list[tuple[float, float, float]]:
        w = make_world("[drive]\nseed = 3")
        poses = []
        for i, cmd in enumerate([(0.5, 0.2, 0.3), (0.0, -0.6, 0.0), (0.3, 0.0, -0.8)]):
            w.set_motor_duties(mix(*cmd))
            for k in range(50):
                w.advance_to((i * 50 + k + 1) * 10_000_000)
                p = w.pose()
                poses.append((p.x_mm, p.y_mm, p.yaw_rad))
        return poses

    free = run()
    monkeypatch.setattr(integrator, "clearance", lambda *_: -1.0)  # always step pymunk
    stepped = run()
    assert np.allclose(free, stepped, rtol=0, atol=1e-6)


def test_imu_at_rest_reads_gravity() -> None:
    w = make_world()
    w.advance_to(10_000_000)
    gyro, accel = w.imu_truth()
    assert gyro == (0.0, 0.0, 0.0)
    assert accel == (0.0, 0.0, GRAVITY_M_S2)


def test_imu_turn_left_is_positive_gyro_z() -> None:
    w = make_world(EXACT_DRIVE)
    drive_for(w, 0.0, 0.0, 0.5, seconds=0.1)
    gyro, _ = w.imu_truth()
    assert gyro == pytest.approx((0.0, 0.0, 1.5))


def test_imu_centripetal_and_braking_acceleration_in_the_body_frame() -> None:
    w = make_world(EXACT_DRIVE)
    drive_for(w, 0.5, 0.0, 0.2, seconds=0.5)  # a left-hand circle: 0.25 m/s at 0.6 rad/s
    _, (ax, ay, az) = w.imu_truth()
    assert ax == pytest.approx(0.0, abs=1e-3)
    assert ay == pytest.approx(0.25 * 0.6, rel=1e-3)  # towards the centre, on the left (+y)
    assert az == GRAVITY_M_S2
    w = make_world("[drive]\nvariation = false\nlag = 0.4")
    drive_for(w, 1.0, 0.0, 0.0, seconds=0.5)
    drive_for(w, 0.0, 0.0, 0.0, seconds=0.01)
    _, (ax, ay, _) = w.imu_truth()
    assert ax < -1.0 and abs(ay) < 1e-6  # decelerating forward motion


def test_distance_travelled_along_a_line_and_a_circle() -> None:
    w = make_world(EXACT_DRIVE)
    drive_for(w, 1.0, 0.0, 0.0, seconds=1.0)
    assert w.distance_travelled == pytest.approx(499.5, abs=1e-6)
    drive_for(w, 0.5, 0.0, 0.5, seconds=1.0)  # mix halves it: 0.25 m/s around the circle
    assert w.distance_travelled == pytest.approx(499.5 + 250.0, abs=0.5)


def test_set_pose_teleports_at_rest() -> None:
    w = make_world(EXACT_DRIVE)
    drive_for(w, 1.0, 0.0, 0.0, seconds=0.2)
    w.set_pose(1000.0, 1200.0, 1.0)
    p = w.pose()
    assert (p.x_mm, p.y_mm, p.yaw_rad) == (1000.0, 1200.0, 1.0)
    w.set_motor_duties((0, 0, 0, 0))
    w.advance_to(w.now_ns + 100_000_000)
    assert (w.pose().x_mm, w.pose().y_mm) == (1000.0, 1200.0)


def test_duties_are_validated() -> None:
    w = make_world()
    with pytest.raises(ValueError):
        w.set_motor_duties((1.0, 0.0, 0.0))
    w.set_motor_duties((2.0, -3.0, 0.5, 0.0))
    assert w.motor_duties == (1.0, -1.0, 0.5, 0.0)
