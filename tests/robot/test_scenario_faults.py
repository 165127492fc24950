"""Scenario faults are armed on the bus and hit the firmware at their time."""

from __future__ import annotations

import dataclasses

import pytest

from robot.assembly import build_robot
from robot.cli import main
from services.fixes import FirmwareFixes
from world.scenario import parse_scenario

FAULTY = """
name = "faulty"
duration_ms = 3000
[[faults]]
t_ms = 1000
device = "pca9685"
kind = "addr_nack"
duration_ms = 200
"""


def test_a_timed_nack_fault_hits_the_motion_task_in_its_window():
    # with h2 the lidar bring-up does not keep motion off the bus, so it writes every ~20 ms
    robot = build_robot(parse_scenario(FAULTY, "faulty"), fixes=FirmwareFixes(h2=True))
    try:
        robot.run(until_ms=3000)
    finally:
        robot.close()
    (fault,) = robot.bus.faults
    assert fault.fired >= 5
    assert all(1_000_000_000 <= t < 1_200_000_000 for t in fault.fired_at_ns)
    assert not [f for f in robot.kernel.findings if f.severity == "failure"]


def test_a_fault_the_bus_cannot_arm_is_a_clear_error(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(FAULTY.replace('device = "pca9685"', 'device = "bus"').replace(
        "addr_nack", "power_loss"))
    assert main(["run", "--quiet", "--scenario", str(bad)]) == 2
    err = capsys.readouterr().err
    # the scenario reader rejects it, on its line, before anything is built
    assert f"{bad}:6: faults[0].device = 'bus'" in err and "needs a device" in err


def test_build_robot_reports_the_bad_fault():
    sc = parse_scenario(FAULTY, "bad")
    bad = dataclasses.replace(sc.faults[0], device="bus", kind="power_loss")
    with pytest.raises(ValueError, match="needs a device"):
        build_robot(dataclasses.replace(sc, faults=(bad,)))
