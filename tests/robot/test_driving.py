"""Driving the assembled robot with host frames: forward, strafe and turn move the body."""

from __future__ import annotations

import math

import pytest

from robot.assembly import build_robot
from services.fixes import FirmwareFixes
from world.scenario import parse_scenario

SCENARIO = """
name = "drive-test"
seed = 3
duration_ms = 5200
[robot]
x_mm = 200.0
y_mm = 177.5
yaw_deg = 0.0
[drive]
variation = false
lag = 1.0
[[timeline]]
t_ms = 2500
cmd = "vector"
long = 0.3
[[timeline]]
t_ms = 3000
cmd = "vector"
[[timeline]]
t_ms = 3500
cmd = "vector"
lat = 0.3
[[timeline]]
t_ms = 4000
cmd = "vector"
[[timeline]]
t_ms = 4500
cmd = "vector"
rot = 0.3
[[timeline]]
t_ms = 5000
cmd = "vector"
"""

#: (start ms, end ms) of each command's effect window, measured after it has settled
SEGMENTS = {"forward": (2500, 3000), "strafe_right": (3500, 4000), "turn_left": (4500, 5000)}


@pytest.fixture(scope="module")
def poses() -> dict[str, tuple]:
    robot = build_robot(parse_scenario(SCENARIO, "drive-test"), fixes=FirmwareFixes(h2=True))
    marks = sorted({t for seg in SEGMENTS.values() for t in seg} | {5200})
    got = {}
    try:
        for t in marks:
            robot.run(until_ms=t + 150)  # the motors follow ~one motion period after a frame
            p = robot.world.pose()
            got[t] = (p.x_mm, p.y_mm, p.yaw_rad)
    finally:
        robot.close()
    assert not [f for f in robot.kernel.findings if f.severity == "failure"]
    return got


def delta(poses: dict, seg: str) -> tuple[float, float, float]:
    a, b = SEGMENTS[seg]
    (x0, y0, w0), (x1, y1, w1) = poses[a], poses[b]
    return x1 - x0, y1 - y0, math.remainder(w1 - w0, math.tau)


def test_forward_moves_along_the_heading(poses):
    dx, dy, dw = delta(poses, "forward")
    # 0.3 of 0.5 m/s for 0.5 s: 75 mm (the slew limit ramps the start)
    assert 40 < dx < 90 and abs(dy) < 10 and abs(dw) < math.radians(5)


def test_strafe_right_moves_to_negative_y(poses):
    dx, dy, dw = delta(poses, "strafe_right")
    assert -90 < dy < -40 and abs(dx) < 10 and abs(dw) < math.radians(5)


def test_turn_left_turns_counter_clockwise(poses):
    dx, dy, dw = delta(poses, "turn_left")
    # 0.3 of 3 rad/s for 0.5 s: 0.45 rad
    assert 0.2 < dw < 0.6 and abs(dx) < 10 and abs(dy) < 10


def test_stop_commands_stop_the_body(poses):
    (x0, y0, w0), (x1, y1, w1) = poses[5000], poses[5200]
    assert math.hypot(x1 - x0, y1 - y0) < 5 and abs(w1 - w0) < math.radians(2)
