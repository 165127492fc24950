"""Faults the firmware survives are reported, and a stuck SDA with a duration lets go (§7)."""

from __future__ import annotations

from pathlib import Path

from devices import faults as F
from devices.i2c_bus import OK, TIMEOUT
from robot.cli import main
from tests.devices.helpers import FakeKernel  # noqa: F401 - the bus helpers' kernel
from tests.devices.test_i2c_bus import Mem, bus_with

POWER_LOSS = """
name = "pca-power-loss"
duration_ms = 9000
[drive]
variation = false
[[timeline]]
t_ms = 4500
cmd = "vector"
long = 0.3
[[timeline]]
t_ms = 5500
cmd = "vector"
[[timeline]]
t_ms = 7700
cmd = "vector"
long = -0.3
[[faults]]
t_ms = 6000
device = "pca9685"
kind = "power_loss"
duration_ms = 1500
[[faults]]
t_ms = 8990
device = "bmi270"
kind = "addr_nack"
count = 1
"""


def test_the_summary_reports_each_fault_and_what_followed(tmp_path: Path, capsys) -> None:
    path = tmp_path / "power.toml"
    path.write_text(POWER_LOSS)
    assert main(["run", "--quiet", "--scenario", str(path)]) == 0
    out = capsys.readouterr().out
    section = out[out.index("Faults (2 in the scenario):"):]
    assert "faults[0] pca9685 power_loss 6000-7500 ms: fired 1 time, first at 6000.0 ms" in section
    # the PCA9685 comes back unconfigured and nothing re-initialises it: the robot stays put,
    # although it drove before and a new command arrives at 7.7 s; the firmware logs nothing
    assert "Serial: nothing" in section.split("faults[1]")[0]
    assert "motion: 0 mm in the 1.5 s after it" in section
    assert "faults[1] bmi270 addr_nack 8990-" in section and "fired 1 time" in section


def test_sda_stuck_with_a_duration_lets_go_by_itself() -> None:
    bus, k = bus_with(Mem())
    bus.add_fault(F.sda_stuck(0x50, nth=1, duration_ns=5_000_000))
    code, _, _ = bus.transfer(0x50, b"\x00", 1, now_ns=0)
    assert code == TIMEOUT and bus.stuck
    assert bus.transfer(0x50, b"\x00", 1, now_ns=4_000_000)[0] == TIMEOUT
    assert bus.transfer(0x50, b"\x00", 1, now_ns=5_100_000)[0] == OK  # no recovery clocks
    assert not bus.stuck


def test_sda_stuck_without_a_duration_stays_until_clocked() -> None:
    bus, k = bus_with(Mem())
    bus.add_fault(F.sda_stuck(0x50, nth=1))
    bus.transfer(0x50, b"\x00", 1, now_ns=0)
    assert bus.transfer(0x50, b"\x00", 1, now_ns=10**9)[0] == TIMEOUT and bus.stuck


def test_a_scenario_sda_stuck_uses_its_duration() -> None:
    from robot.assembly import make_fault
    from world.scenario import parse_scenario
    sc = parse_scenario('[[faults]]\nt_ms = 10\ndevice = "bus"\nkind = "sda_stuck"\n'
                        'duration_ms = 300\n')
    fault = make_fault(sc.faults[0])
    assert fault.kind == F.SDA_STUCK and fault.duration_ns == 300_000_000
