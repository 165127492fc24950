"""The timeline plot's default window: past boot, where the system works, named in the title
and the report; ``--window`` overrides it."""

from __future__ import annotations

import json

import pytest

from emu.trace import analyze, load
from emu.trace import format as F
from emu.trace import report as R
from emu.trace import window as W
from emu.trace.states import RUNNING
from robot.cli import main

ROBOT_MS = 2500


@pytest.fixture(scope="module")
def robot(tmp_path_factory):
    """The robot for 2.5 s of virtual time (boot, setup, then the control loops)."""
    d = tmp_path_factory.mktemp("robot")
    assert main(["trace", "robot", "--until-ms", str(ROBOT_MS), "--out-dir", str(d),
                 "--vcd"]) == 0
    trace = load(d / "robot.bbtrace")
    return d, trace, analyze(trace)


def _titles(monkeypatch) -> list[str]:
    """Collect the titles of the timeline plots drawn from now on."""
    seen: list[str] = []
    save = R._save

    def spy(fig, path):
        seen.append(fig.axes[0].get_title())
        return save(fig, path)

    monkeypatch.setattr(R, "_save", spy)
    return seen


def _raw_times(trace) -> tuple[list[tuple[int, str, int]], list[int]]:
    """Straight from the records: every task run started (a core switching to another
    non-idle task: time, task, core) and every bus transaction's start."""
    running: dict[int, int] = {}
    runs: list[tuple[int, str, int]] = []
    bus: list[int] = []
    for ev in trace.events():
        code, t = ev[0], ev[1]
        if code == F.START:
            running.clear()
        elif code == F.SWITCH:
            core, nxt = ev[2], ev[3]
            if running.get(core) != nxt:
                running[core] = nxt
                if not trace.tasks[nxt].is_idle:
                    runs.append((t, trace.tasks[nxt].name, core))
        elif code == F.EVENT and ev[3] == "i2c":
            bus.append(ev[4].get("start_ns", t))
    return runs, bus


def _raw_activity(times, lo: int, hi: int) -> tuple[int, int, set[str], set[int]]:
    """Task runs and bus transactions started in [lo, hi), the tasks that ran, the cores."""
    runs = [r for r in times[0] if lo <= r[0] < hi]
    return (len(runs), sum(1 for t in times[1] if lo <= t < hi), {r[1] for r in runs},
            {r[2] for r in runs})


def _last_create(trace) -> int:
    return max(ev[1] for ev in trace.events() if ev[0] == F.CREATE)


def test_the_robot_window_is_past_boot_and_busy(robot):
    _, trace, a = robot
    pw = a.data["plot_window"]
    boot = _last_create(trace)
    assert boot >= 500_000_000  # the robot's setup creates its last tasks well after the
    # idle boot delay (300 ms)
    assert pw["rule"] == "after_boot" and pw["boot_end_ns"] == boot
    assert boot <= pw["start_ns"] and pw["end_ns"] == pw["start_ns"] + W.WIDTH_NS
    assert pw["end_ns"] <= ROBOT_MS * 1_000_000 and pw["start_ns"] % W.STEP_NS == 0
    runs, bus, tasks, cores = _raw_activity(_raw_times(trace), pw["start_ns"], pw["end_ns"])
    assert (pw["task_runs"], pw["bus_transactions"]) == (runs, bus)
    assert bus >= 10 and runs >= 20
    assert len(tasks) >= 4 and {"lidar", "loopTask"} <= tasks and 1 in cores


def test_the_robot_window_is_the_busiest_after_boot(robot):
    """No candidate after boot has more activity; the chosen one is the middle of the first
    stretch of consecutive best candidates."""
    _, trace, a = robot
    pw = a.data["plot_window"]
    best = pw["task_runs"] + pw["bus_transactions"]
    times = _raw_times(trace)
    first = -(-pw["boot_end_ns"] // W.STEP_NS) * W.STEP_NS
    starts = range(first, ROBOT_MS * 1_000_000 - W.WIDTH_NS + 1, W.STEP_NS)
    scores = [sum(_raw_activity(times, lo, lo + W.WIDTH_NS)[:2]) for lo in starts]
    assert max(scores) == best
    i = scores.index(best)
    n = 1
    while i + n < len(scores) and scores[i + n] == best:
        n += 1
    assert pw["start_ns"] == starts[i + (n - 1) // 2]
    boot_burst = max(sum(_raw_activity(times, lo, lo + W.WIDTH_NS)[:2])
                     for lo in range(0, first, W.STEP_NS))
    assert boot_burst > best  # the I2C scan at boot is busier: the rule leaves it out


def test_the_title_and_the_report_name_the_window_and_why(robot, tmp_path, monkeypatch, capsys):
    d, _, a = robot
    pw = a.data["plot_window"]
    titles = _titles(monkeypatch)
    assert main(["report", str(d / "robot.bbtrace"), "--png", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    which = W.label(pw)
    boot = W.ms(pw["boot_end_ns"])
    assert titles[0].startswith(f"Per-core timeline, {which}\nthe busiest 20 ms after boot "
                                f"(the last task was created at {boot} ms): ")
    assert f"{pw['task_runs']} task runs, {pw['bus_transactions']} bus transactions" in titles[0]
    assert f"Timeline plot: {which}: the busiest 20 ms after boot" in out
    assert (tmp_path / "timeline.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert main(["report", str(d / "robot.bbtrace"), "--format", "json"]) == 0
    assert json.loads(capsys.readouterr().out)["plot_window"] == pw


def test_window_still_overrides(robot, tmp_path, monkeypatch, capsys):
    d, _, _ = robot
    titles = _titles(monkeypatch)
    assert main(["report", str(d / "robot.bbtrace"), "--format", "json", "--window",
                 "300:340", "--png", str(tmp_path)]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["plot_window"] == {"start_ns": 300_000_000, "end_ns": 340_000_000,
                                   "rule": "given", "reason": "as given"}
    assert titles[0] == "Per-core timeline, window 300-340 ms\nas given"


def test_the_plot_draws_the_chosen_window(robot):
    """What the timeline collects for the chosen window: runs on core 1 and bus spans."""
    _, trace, a = robot
    pw = a.data["plot_window"]
    c = R._Collect(trace, pw["start_ns"], pw["end_ns"]).collect()
    assert len(c.cores[1]) >= 20 and len(c.buses["i2c0"]) >= 10
    ran = {trace.tasks[t].name for t, spans in c.tasks.items()
           if any(v == RUNNING for _, _, v in spans)}
    assert len(ran) >= 4 and {"lidar", "loopTask"} <= ran


def test_a_small_program_gets_its_busiest_window(periodic_trace, monkeypatch, tmp_path):
    """per/hi (39 ms, all tasks created at 0): the plot lands where hi preempts per."""
    pw = analyze(periodic_trace).data["plot_window"]
    assert pw["rule"] == "busiest" and pw["reason"].startswith("the busiest 20 ms of the run: ")
    lo, hi = pw["start_ns"], pw["end_ns"]
    assert hi - lo == W.WIDTH_NS and hi <= 39_000_000
    times = _raw_times(periodic_trace)
    runs, bus, tasks, _ = _raw_activity(times, lo, hi)
    assert (runs, bus) == (pw["task_runs"], pw["bus_transactions"])
    assert {"per", "hi"} <= tasks and lo <= 10_000_000 and 16_500_000 <= hi  # hi's 1st job
    for k in range(0, (39_000_000 - W.WIDTH_NS) // W.STEP_NS + 1):
        other = _raw_activity(times, k * W.STEP_NS, k * W.STEP_NS + W.WIDTH_NS)
        assert other[0] + other[1] <= runs + bus
    titles = _titles(monkeypatch)
    R.plot_timeline(periodic_trace, str(tmp_path / "t.png"))  # no window, no analysis
    assert titles == [f"Per-core timeline, {W.label(pw)}\n{pw['reason']}"]


def test_a_run_shorter_than_the_plot_is_shown_whole(small_trace):
    _, trace = small_trace
    pw = analyze(trace).data["plot_window"]
    assert (pw["start_ns"], pw["end_ns"], pw["reason"]) == (0, 20_000_000, "the whole run")


def _act(runs: dict[int, int] = {}, bus: dict[int, int] = {}) -> W.Activity:  # noqa: B006
    a = W.Activity()
    for ms, n in runs.items():
        for _ in range(n):
            a.run(ms * 1_000_000)
    for ms, n in bus.items():
        for _ in range(n):
            a.transaction(ms * 1_000_000)
    return a


@pytest.mark.parametrize("runs, bus, boot_ms, end_ms, want", [
    # busiest after boot (starts 63..80 hold all five, the middle one wins: the burst sits
    # 10 ms into the plot); the busier boot burst before it is left out
    ({1: 50, 60: 3, 81: 4}, {82: 1}, 40, 100, (71, "after_boot", 4, 1)),
    # a tie between two stretches: the middle of the first one (starts 40..55)
    ({55: 2, 85: 2}, {}, 40, 100, (47, "after_boot", 2, 0)),
    # the best candidates are 40..45 (none before the boot)
    ({45: 2}, {}, 40, 100, (42, "after_boot", 2, 0)),
    # the last creation leaves less than a plot width: the whole run is searched (0..12)
    ({12: 5, 90: 1}, {}, 85, 100, (6, "busiest", 5, 0)),
    # nothing after boot: the whole run is searched
    ({12: 5}, {}, 40, 100, (6, "busiest", 5, 0)),
    # the last candidate ends at the end of the run
    ({38: 1}, {}, 0, 39, (19, "busiest", 1, 0)),
])
def test_choose(runs, bus, boot_ms, end_ms, want):
    pw = W.choose(_act(runs, bus), 0, end_ms * 1_000_000, boot_ms * 1_000_000)
    got = (pw["start_ns"] // 1_000_000, pw["rule"], pw["task_runs"], pw["bus_transactions"])
    assert got == want
    assert pw["end_ns"] - pw["start_ns"] == W.WIDTH_NS and pw["end_ns"] <= end_ms * 1_000_000


def test_choose_with_nothing_running():
    pw = W.choose(W.Activity(), 0, 100_000_000, None)
    assert (pw["start_ns"], pw["end_ns"], pw["rule"]) == (0, 20_000_000, "first")
    assert pw["reason"] == "nothing runs in this trace: its first 20 ms"


def test_the_choice_is_deterministic(periodic_trace, tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    R.write_pngs(periodic_trace, analyze(periodic_trace), a)
    R.write_pngs(periodic_trace, analyze(periodic_trace), b)
    assert (a / "timeline.png").read_bytes() == (b / "timeline.png").read_bytes()
