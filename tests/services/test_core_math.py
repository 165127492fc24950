"""Odometry2D, Rot2, deg/rad, KinematicModel, DriveDir (svc-motion-odom.md sections 0, 2.1, 4)."""

from __future__ import annotations

import math

import pytest

from services.config.c_numbers import f32
from services.core.drive_defs import DRIVE_SIGNS, DriveDir, drive_vector
from services.core.kinematic_model import KinematicModel
from services.core.odometry_lib import Odometry2D, Pose2D
from services.core.transforms import Rot2, deg2rad, rad2deg


def test_drive_dir_values():
    assert [(d.name, int(d)) for d in DriveDir] == [
        ("STOP", 0), ("FWD", 1), ("BACK", 2), ("STRAFE_L", 3), ("STRAFE_R", 4), ("TURN_L", 5),
        ("TURN_R", 6)]
    assert set(DRIVE_SIGNS) == set(DriveDir)
    assert drive_vector(7, 1.0) is None and drive_vector(255, 1.0) is None
    assert drive_vector(DriveDir.STOP, math.nan) == (0.0, 0.0, 0.0)


def test_integrate_uses_previous_heading_then_sets_absolute_degrees():
    o = Odometry2D()
    o.integrate(100.0, 0.0, 90.0)  # moves along the old heading 0, then yaw := 90 deg
    p = o.pose
    assert (p.x_mm, p.y_mm) == (100.0, 0.0) and p.yaw_rad == f32(math.pi / 2)
    o.integrate(100.0, 0.0, 90.0)  # now forward is +y (left)
    p = o.pose
    assert p.x_mm == pytest.approx(100.0, abs=1e-4) and p.y_mm == 100.0


def test_integrate_body_lateral_is_left():
    o = Odometry2D()
    o.integrate(0.0, 50.0, 0.0)
    assert (o.pose.x_mm, o.pose.y_mm) == (0.0, 50.0)


def test_square_returns_home():
    o = Odometry2D()
    for k in range(1, 5):
        o.integrate(250.0, 0.0, 90.0 * k)
    p = o.pose
    assert p.x_mm == pytest.approx(0.0, abs=1e-3) and p.y_mm == pytest.approx(0.0, abs=1e-3)


@pytest.mark.parametrize("deg,rad", [
    (270.0, -math.pi / 2), (-270.0, math.pi / 2), (90.0, math.pi / 2),
    (180.0, -math.pi),  # float(pi) > double PI, so 180 deg wraps to about -pi
    (540.0, math.pi), (720.0, 2 * math.pi),  # wrapped once only
])
def test_yaw_wrapped_once(deg, rad):
    o = Odometry2D()
    o.integrate(0.0, 0.0, deg)
    assert o.pose.yaw_rad == pytest.approx(rad, abs=1e-6)


def test_get_pose_yaw_in_degrees_and_reset():
    o = Odometry2D()
    o.integrate(1.0, 2.0, 45.0)
    got = o.get_pose()
    assert got.yaw_rad == pytest.approx(45.0, abs=1e-5)  # [defect] degrees in the yaw field
    o.reset()
    assert o.pose == Pose2D()


def test_pose_values_are_float32():
    o = Odometry2D()
    o.integrate(0.1, 0.0, 0.0)
    assert o.pose.x_mm == f32(0.1) != 0.1


def test_rot2():
    x, y = Rot2.from_yaw(math.pi / 2).apply(1.0, 0.0)
    assert x == pytest.approx(0.0, abs=1e-7) and y == 1.0
    x, y = Rot2.from_yaw(math.pi).apply(2.0, 3.0)
    assert (x, y) == pytest.approx((-2.0, -3.0), abs=1e-6)
    assert Rot2.from_yaw(0.0).apply(5.0, -7.0) == (5.0, -7.0)


def test_deg_rad():
    assert deg2rad(180.0) == f32(math.pi) and rad2deg(math.pi) == 180.0
    assert deg2rad(90.0) == f32(math.pi / 2)


def test_kinematic_model_defaults_and_prediction():
    m = KinematicModel()
    assert (m.k_lin_fwd_mm_s, m.k_lin_lat_mm_s, m.k_rot_rad_s, m.calibrated) == (0, 0, 0, False)
    m = KinematicModel(400.0, 300.0, 4.0, True)
    assert m.predict(0.5, -0.5, 0.25) == (200.0, -150.0, 1.0)
