"""The event hash is a function of what happened, not of how the run was sliced (issue 20 §8)."""

from __future__ import annotations

import pytest

from robot.assembly import build_robot
from world.scenario import default_scenario, parse_scenario


def _robot_hash(slices: int, until_ms: float = 1500.0, text: str | None = None) -> str:
    sc = default_scenario() if text is None else parse_scenario(text, "h")
    robot = build_robot(sc)
    try:
        for i in range(1, slices + 1):
            robot.run(until_ms=until_ms * i / slices)
        return robot.event_hash()
    finally:
        robot.close()


@pytest.mark.parametrize("slices", [7, 40])
def test_the_robot_hash_does_not_depend_on_slicing(slices):
    # slice ends fall inside the ToF task's I/O waits: the kernel's fast path and its slow path
    # (block, idle, wake) must hash alike
    assert _robot_hash(slices) == _robot_hash(1)


def test_the_robot_hash_covers_the_world():
    drive = ('name = "h"\nduration_ms = 6000\nseed = {seed}\n[[timeline]]\nt_ms = 4500\n'
             'cmd = "vector"\nlong = 0.4\n')
    a = _robot_hash(1, 5500, drive.format(seed=1))
    b = _robot_hash(1, 5500, drive.format(seed=3))  # other wheel gains: another end pose
    assert a.rsplit("-", 1)[1] != b.rsplit("-", 1)[1]
