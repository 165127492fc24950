"""The run summary's figures do not depend on how the kernel reports an I/O wait."""

from __future__ import annotations

from emu.assembly import build_robot
from emu.hooks import Monitor
from emu.run_summary import RunSummary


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
