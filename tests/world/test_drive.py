"""Drive plant: the inverse mix at the spec speeds, lag, and the configured imperfections."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests.world.helpers import EXACT_DRIVE, drive_for, make_world
from world.drive import MIX, UNMIX, effort_twist, mix

STEP_FRACTION = 999 / 1000  # positions advance with the previous step's velocity


def test_unmix_is_the_pseudo_inverse() -> None:
    assert np.allclose(UNMIX, MIX.T / 4)
    assert np.allclose(UNMIX @ MIX, np.eye(3))


@pytest.mark.parametrize(("cmd", "pattern"), [
    ((1, 0, 0), (1, -1, 1, -1)),  # forward [+,-,+,-] (MotionLib bench-confirmed patterns)
    ((0, 1, 0), (1, 1, -1, -1)),  # strafe right
    ((0, 0, 1), (1, -1, -1, 1)),  # turn left
])
def test_mix_sign_patterns(cmd: tuple[float, float, float], pattern: tuple[int, ...]) -> None:
    assert mix(*cmd) == pattern
    assert np.allclose(effort_twist(mix(*cmd)), cmd)


@pytest.mark.parametrize(("cmd", "dx", "dy", "dyaw"), [
    ((1.0, 0.0, 0.0), 500.0, 0.0, 0.0),  # forward: 0.5 m/s
    ((0.0, 1.0, 0.0), 0.0, -500.0, 0.0),  # strafe right: towards -y
    ((0.0, 0.0, 1.0), 0.0, 0.0, 3.0),  # turn left: +3 rad/s, counter-clockwise
    ((0.5, 0.0, 0.0), 250.0, 0.0, 0.0),
    ((0.0, -0.4, 0.0), 0.0, 200.0, 0.0),
    ((0.0, 0.0, -0.2), 0.0, 0.0, -0.6),
])
def test_exact_drive_moves_as_the_mix_says(cmd: tuple[float, float, float], dx: float,
                                           dy: float, dyaw: float) -> None:
    w = make_world(EXACT_DRIVE)
    drive_for(w, *cmd, seconds=1.0)
    p = w.pose()
    assert p.x_mm - 2000 == pytest.approx(dx * STEP_FRACTION, abs=1e-6)
    assert p.y_mm - 2000 == pytest.approx(dy * STEP_FRACTION, abs=1e-6)
    assert p.yaw_rad == pytest.approx(dyaw * STEP_FRACTION, abs=1e-9)
    v = w.velocity()
    assert (v.forward_mm_s, -v.left_mm_s) == pytest.approx((dx, -dy), abs=1e-6)
    assert v.yaw_rate_rad_s == pytest.approx(dyaw, abs=1e-9)


def test_drive_in_the_body_frame_follows_the_heading() -> None:
    w = make_world(EXACT_DRIVE, yaw_deg=90.0)
    drive_for(w, 1.0, 0.0, 0.0, seconds=0.5)  # facing +y: forward is +y
    p = w.pose()
    assert (p.x_mm, p.y_mm - 2000) == pytest.approx((2000.0, 250.0), abs=0.6)
    drive_for(w, 0.0, 1.0, 0.0, seconds=0.5)  # strafe right: towards +x
    assert w.pose().x_mm - 2000 == pytest.approx(250.0, abs=0.6)


def test_first_order_lag_per_control_step() -> None:
    w = make_world("[drive]\nvariation = false\nlag = 0.4\ncontrol_step_ms = 20")
    drive_for(w, 1.0, 0.0, 0.0, seconds=0.020)
    assert w.velocity().forward_mm_s == pytest.approx(0.4 * 500, rel=1e-9)
    drive_for(w, 1.0, 0.0, 0.0, seconds=0.020)
    assert w.velocity().forward_mm_s == pytest.approx((1 - 0.6**2) * 500, rel=1e-9)
    drive_for(w, 1.0, 0.0, 0.0, seconds=1.0)
    assert w.velocity().forward_mm_s == pytest.approx(500, rel=1e-6)


def test_speeds_are_configurable() -> None:
    w = make_world(EXACT_DRIVE + "linear_speed_mm_s = 300.0\nyaw_rate_rad_s = 2.0")
    drive_for(w, 1.0, 0.0, 1.0, seconds=0.1)  # mix scales (1, 0, 1) to half of each
    v = w.velocity()
    # (the body turned by w*dt since its velocity was set: cos(0.001) in the body frame)
    assert (v.forward_mm_s, v.yaw_rate_rad_s) == pytest.approx((150.0, 1.0), rel=1e-5)


def test_per_run_draws_stay_in_their_ranges_and_depend_on_the_seed() -> None:
    draws = set()
    for seed in range(20):
        w = make_world(f"[drive]\nseed = {seed}")
        gains, c = np.array(w.drive.gains), w.drive.coupling
        assert ((0.7 <= gains) & (gains <= 1.3)).all()
        cross = np.array([c[2, 0], c[2, 1], c[0, 2], c[1, 2]])
        assert (np.abs(cross) <= 0.25).all()
        assert np.allclose(np.diag(c), 1) and c[0, 1] == c[1, 0] == 0
        draws.add(tuple(gains))
    assert len(draws) == 20


def test_straight_command_drifts_as_drawn() -> None:
    """Gains and coupling turn a pure forward command into a predictable curve."""
    w = make_world("[drive]\nvibration = 0.0\nseed = 5")
    duties = mix(0.5, 0.0, 0.0)
    expected = effort_twist(duties, w.drive.gains, w.drive.coupling)
    assert abs(expected[2]) > 0.01 or abs(expected[1]) > 0.01  # it does drift
    drive_for(w, 0.5, 0.0, 0.0, seconds=1.0)
    v = w.velocity()
    assert v.forward_mm_s == pytest.approx(expected[0] * 500, rel=1e-4)
    assert v.left_mm_s == pytest.approx(-expected[1] * 500, rel=1e-2, abs=0.05)
    assert v.yaw_rate_rad_s == pytest.approx(expected[2] * 3.0, rel=1e-6)


def test_configured_gains_give_the_predicted_yaw_drift() -> None:
    w = make_world("[drive]\nvibration = 0.0\ncoupling = 0.0\ngains = [1.3, 1.0, 1.0, 0.7]")
    drive_for(w, 1.0, 0.0, 0.0, seconds=1.0)
    # R_eff = (g0 d0 - g1 d1 - g2 d2 + g3 d3) / 4 with d = (1, -1, 1, -1): (1.3 + 1 - 1 - 0.7) / 4
    assert w.velocity().yaw_rate_rad_s == pytest.approx(0.15 * 3.0, rel=1e-6)
    assert w.pose().yaw_rad > 0.4


def test_configured_cross_terms() -> None:
    w = make_world("[drive]\nvibration = 0.0\ngains = [1, 1, 1, 1]\n"
                   "cross_terms = [0.2, 0.0, 0.0, 0.0]")
    drive_for(w, 1.0, 0.0, 0.0, seconds=1.0)  # 20 % of forward leaks into rotation
    assert w.velocity().yaw_rate_rad_s == pytest.approx(0.2 * 3.0, rel=1e-6)


def test_vibration_noise_is_zero_mean_with_the_configured_spread() -> None:
    w = make_world("[drive]\nvibration = 0.06\nlag = 1.0\ngains = [1, 1, 1, 1]\ncoupling = 0.0")
    w.set_motor_duties(mix(0.0, 0.0, 0.5))  # turn in place: the noise moves it only a little
    rates = []
    for i in range(1, 2001):  # one sample per 20 ms control step (noise is held for a step)
        w.advance_to(i * 20_000_000)
        rates.append(w.velocity().yaw_rate_rad_s)
    rates_n = np.array(rates) / 3.0
    assert abs(rates_n.mean() - 0.5) < 0.01
    assert rates_n.std() == pytest.approx(0.06, rel=0.1)
    assert math.hypot(w.pose().x_mm - 2000, w.pose().y_mm - 2000) < 200


def test_no_vibration_while_the_motors_are_off() -> None:
    w = make_world("[drive]\nvibration = 0.5")
    w.advance_to(1_000_000_000)
    assert w.pose().x_mm == 2000 and w.velocity().yaw_rate_rad_s == 0
    assert math.isclose(w.distance_travelled, 0.0)
