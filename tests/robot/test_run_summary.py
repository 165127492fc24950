"""The run summary's figures do not depend on how the kernel reports an I/O wait."""

from __future__ import annotations

import pytest

from emu.hooks import Monitor
from robot.assembly import build_robot
from robot.robot_run import imu_ready_line
from robot.run_summary import RunSummary
from services.fixes import FirmwareFixes


class _Expanded(RunSummary):
    """Takes each fast-path I/O wait as the four events it stands for (the reference)."""

    io_wait = Monitor.io_wait


def test_io_wait_in_one_call_gives_the_same_summary():
    compact, expanded = RunSummary(), _Expanded()
    robot = build_robot(monitors=[compact, expanded])
    try:
        robot.run(until_ms=4000)
    finally:
        robot.close()
    rows = compact.task_rows(4_000_000_000)
    assert rows == expanded.task_rows(4_000_000_000)
    by_task = {r["task"]: r for r in rows}
    assert by_task["loopTask"]["cpu_pct"] > 0 and by_task["loopTask"]["activations"] > 1000
    assert compact.holds.keys() == expanded.holds.keys() == {"g_i2cMutex"}
    h, g = compact.holds["g_i2cMutex"], expanded.holds["g_i2cMutex"]
    assert (h.takes, h.timeouts, h.longest, h.total) == (g.takes, g.timeouts, g.longest, g.total)


def _phases(fixes: FirmwareFixes, until_ms: int) -> tuple[list[dict], str]:
    summary = RunSummary()
    robot = build_robot(fixes=fixes, monitors=[summary])
    try:
        robot.run(until_ms=until_ms)
        line = imu_ready_line(robot, robot.kernel.now_ns)
    finally:
        robot.close()
    return [r for r in summary.task_rows(until_ms * 1_000_000) if r["task"] == "odom"], line


def test_odom_reports_its_calibration_and_its_periodic_loop_as_phases():
    rows, line = _phases(FirmwareFixes(h2=True), 4000)  # h2: the IMU is ready at ~2.6 s
    assert [r["phase"] for r in rows] == ["init+calib", "periodic"]
    init, loop = rows
    assert init["from_ms"] == pytest.approx(573, abs=2) and init["to_ms"] == loop["from_ms"]
    assert 2000 < loop["from_ms"] < 3500
    assert loop["rate_hz"] == pytest.approx(200, rel=0.03)  # its own rate, not the run's
    assert loop["period_p50_ms"] == pytest.approx(5.0, abs=0.01)
    assert init["period_p50_ms"] == pytest.approx(4.0, abs=1.5)  # delay(4) between samples
    assert line.startswith(f"IMU: ready at {loop['from_ms']:.1f} ms of this boot")


def test_faithful_odom_is_still_calibrating_and_the_summary_says_so():
    rows, line = _phases(FirmwareFixes(), 4000)
    assert [r["phase"] for r in rows] == ["init+calib"]
    assert rows[0]["to_ms"] == 4000
    assert line.startswith("IMU: not ready within the run")


def test_summary_table_prints_a_row_per_phase(capsys):
    from robot.cli import main
    assert main(["run", "--quiet", "--duration-ms", "3500", "--fix", "h2"]) == 0
    out = capsys.readouterr().out
    odom = [ln.split() for ln in out.splitlines()
            if ln.startswith("  odom ") and len(ln.split()) == 11]
    assert [r[1].split("@")[0] for r in odom] == ["init+calib", "periodic"]
    assert float(odom[1][5]) > 150  # the periodic loop's own rate (Hz)
    assert "IMU: ready at " in out
