"""NaN, inf and huge numbers in commands and config: the firmware runs on, as on the chip.

On the ESP32-S3 floats never trap: a NaN passes the firmware's clamps and lroundf(NaN) gives
0x7fffffff. The emulated firmware must do the same instead of dying with a Python ValueError
(issue 20 §1); tests/robot/scenarios/nan_command.toml is the scenario that shows the effect.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from robot.assembly import HOST_CLIENT, build_robot
from services.fixes import FirmwareFixes
from services.net.ws_codec import encode_vector
from tests.config_dirs import key_root
from world.scenario import load_scenario, parse_scenario

SCENARIO = Path(__file__).parent / "scenarios" / "nan_command.toml"
QUIET = 'name = "bad-floats"\nduration_ms = 8000\n[drive]\nvariation = false\n'
FULL_REVERSE = (-1.0, -1.0, -1.0, -1.0)
H2 = FirmwareFixes(h2=True)  # the ToF task lets go of the bus: every motion pass writes (H2, H3)


def _watch_motors(robot):
    """Record (t_ms, duties) each time the motor bridges change."""
    seen: list[tuple[float, tuple[float, ...]]] = []
    world = robot.world
    original = world.set_motor_duties

    def record(duties):
        original(duties)
        seen.append((robot.kernel.now_ns / 1e6, tuple(duties)))

    world.set_motor_duties = record
    return seen


def _failures(robot):
    return [f for f in robot.kernel.findings if f.severity == "failure"]


def test_nan_rotation_drives_every_wheel_full_reverse_then_the_timeout_stops_it():
    robot = build_robot(load_scenario(SCENARIO), fixes=H2)
    try:
        robot.run(until_ms=4990)
        seen = _watch_motors(robot)
        robot.run(until_ms=5150)  # the drive's lag has let the forward motion die out
        x0 = robot.world.pose().x_mm
        robot.run(until_ms=5290)
        x1 = robot.world.pose().x_mm
        robot.run(until_ms=7000)
    finally:
        robot.close()
    assert not _failures(robot), robot.kernel.findings
    reverse = [t for t, d in seen if d == FULL_REVERSE]
    assert reverse and 5000 <= reverse[0] < 5040  # the first motion pass after the frame
    assert abs(x1 - x0) < 0.5  # four wheels fighting at full power: the robot stays put
    stop = [t for t, d in seen if t > reverse[0] and d == (0.0, 0.0, 0.0, 0.0)]
    # teleop_timeout_ms (500) after the last motion pass that saw the real command (at 5000 ms)
    assert stop and 5400 <= stop[0] <= 5000 + 500 + 100
    assert seen[-1][1] == (0.0, 0.0, 0.0, 0.0)


SLOW = pytest.mark.slow


@pytest.mark.parametrize("frame", [
    encode_vector(7, 0.0, 0.0, float("nan")), encode_vector(8, float("inf"), 0.0, float("nan")),
    pytest.param('{"log":nan,"lat":0,"rot":0}', marks=SLOW),
    pytest.param('{"rot":-nan(0x1)}', marks=SLOW),
])
def test_nan_vectors_never_crash_the_firmware(frame):
    robot = build_robot(parse_scenario(QUIET, "bad-floats"), fixes=H2)
    try:
        robot.net.inject(encode_vector(1, 0.4, 0.0, 0.0), HOST_CLIENT, at_ms=4700)
        robot.net.inject(frame, HOST_CLIENT, at_ms=4800)
        robot.net.inject(encode_vector(9, -0.4, 0.0, 0.0), HOST_CLIENT, at_ms=5600)
        robot.run(until_ms=5590)
        x0 = robot.world.pose().x_mm
        robot.run(until_ms=6800)  # the slew limit takes 0.7 s from +1 to -0.4
        x1 = robot.world.pose().x_mm
    finally:
        robot.close()
    assert not _failures(robot), robot.kernel.findings
    assert x0 - x1 > 20  # a valid command afterwards still drives (backwards: off the wall)


@pytest.mark.parametrize("key, value", [
    ("heading_kp", "inf"), ("max_rot_speed", "nan"), ("heading_kp", "9" * 500),
    ("control_rate_hz", "9" * 500),
    *(pytest.param(k, v, marks=SLOW) for k, v in (
        ("heading_kd", "-inf"), ("max_linear_speed", "nan"), ("slew_rate", "nan"),
        ("input_deadband", "nan"), ("slew_rate", "-inf"), ("control_rate_hz", "-2147483648"))),
])
def test_bad_motion_config_numbers_never_crash_the_firmware(tmp_path, key, value):
    robot = build_robot(parse_scenario(QUIET, "bad-floats"), fixes=H2,
                        fs_root=key_root(tmp_path, "motion.cfg", key, value))
    try:
        seen = _watch_motors(robot)
        robot.net.inject(encode_vector(1, 0.5, 0.0, 0.0), HOST_CLIENT, at_ms=4800)
        robot.run(until_ms=5400)
    finally:
        robot.close()
    assert not _failures(robot), robot.kernel.findings
    assert any(any(d) for _, d in seen)  # the command reached the motors


def test_nan_heading_gain_turns_a_straight_drive_into_four_wheels_in_reverse(tmp_path):
    robot = build_robot(parse_scenario(QUIET, "bad-floats"), fixes=H2,
                        fs_root=key_root(tmp_path, "motion.cfg", "heading_kp", "nan"))
    try:
        seen = _watch_motors(robot)
        robot.net.inject(encode_vector(1, 0.5, 0.0, 0.0), HOST_CLIENT, at_ms=4800)
        robot.run(until_ms=5400)
    finally:
        robot.close()
    assert not _failures(robot)
    # heading hold engages for a pure translation; kp * error is NaN, so is the correction
    assert FULL_REVERSE in [d for _, d in seen]
