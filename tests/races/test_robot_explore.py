"""The robot as an exploration target: fork snapshots against runs from scratch, replays,
accept rules, workers, crashing children, the Hypothesis strategy and the command line."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from hypothesis import given

from emu.choice import Point
from emu.detectors import Accept
from emu.explore import explore
from emu.snapshot import fork_available
from emu.testing import ScheduleFailure, race_settings, robot_schedules, run_schedule
from robot.robot_explore import (
    KNOWN_FINDINGS,
    RobotReplay,
    RobotTarget,
    WindowSpec,
    _littlefs_of,
    explore_robot,
    known_accepts,
    load_replay,
    make_runner,
    resolve_mode,
)
from tests.races.robot_rigs import no_hold_over_500us

ROOT = Path(__file__).resolve().parents[2]
needs_fork = pytest.mark.skipif(not fork_available(), reason="this platform does not fork")

SHORT = RobotTarget(after_ms=4000, window_ms=40, profile="shipped")
KNOWN = RobotTarget(after_ms=4000, window_ms=100, profile="shipped")  # shows known findings
PARAMS = {"seed": 3, "depth": 3, "k": 400, "max_delay_us": 1000}  # k: the window has ~460


def _hashes(mode: str, jobs: list, target: RobotTarget = SHORT) -> list[tuple[str, list]]:
    spec = WindowSpec(target, None, strategy="pct")
    r = make_runner(spec, 1, mode)
    try:
        return [(res.event_hash, res.log) for res in (r.run(j) for j in jobs)]
    finally:
        r.close()


JOBS = [("plan", ()), ("run", 1, PARAMS), ("run", 2, PARAMS), ("plan", [(5, 700), (40, 3)])]


@needs_fork
def test_forked_windows_match_runs_from_scratch():
    forked = _hashes("fork", JOBS)
    scratch = _hashes("scratch", JOBS)
    assert forked == scratch
    assert len({h for h, _ in forked}) >= 3  # the schedules differ (a PCT run may be nominal)
    assert forked[3][1] and all(isinstance(p, Point) and a > 0 for p, a in forked[3][1])


@needs_fork
def test_indices_are_rebased_to_the_window_and_points_count_from_boot():
    (h0, log0), (h1, log1) = _hashes("fork", [("plan", ()), ("plan", [(0, 1), (1, 400)])])
    assert log0 == [] and h1 != h0
    # plan index 1 is the window's second choice; the log names it by its point, counted
    # from boot, and a plan of that point is the same schedule, forked or from scratch
    spec = WindowSpec(SHORT, None)
    r = make_runner(spec, 1, "fork")
    try:
        res = r.run(("plan", [(1, 400)]))
        (p, a), = res.log
        again = r.run(("plan", [(p, a)]))
    finally:
        r.close()
    assert res.base > 1000 and isinstance(p, Point) and a == 400
    assert again.event_hash == res.event_hash and again.log == res.log
    scratch = _hashes("scratch", [("plan", [(p, a)])])
    assert scratch == [(res.event_hash, res.log)]
    nom = SHORT.nominal_points()
    assert p in nom.points and len(nom.points) == SHORT.choice_points() > 100
    assert set(nom.focus) <= set(nom.points) and nom.focus


def test_the_fallback_gives_the_same_results(monkeypatch):
    """Where fork is unavailable (forced here) every schedule runs from scratch, same results."""
    ref = explore_robot(SHORT, runs=3, detectors=None, keep_hashes=True, snapshot="fork")
    monkeypatch.setenv("BUGBOT_NO_FORK", "1")
    assert not fork_available() and resolve_mode("fork") == "scratch"
    res = explore_robot(SHORT, runs=3, detectors=None, keep_hashes=True, jobs=2)
    assert res.snapshot == "scratch" and res.jobs == 1
    assert res.hashes == ref.hashes and len(ref.hashes) == 3


@needs_fork
@pytest.mark.parametrize("job", [
    pytest.param(("run", 1, PARAMS), id="pct1"),
    pytest.param(("run", 2, {**PARAMS, "seed": 9}), id="pct2", marks=pytest.mark.slow),
    pytest.param(("plan", [(12, 900)]), id="plan", marks=pytest.mark.slow)])
def test_replay_of_a_forked_schedule_replays_in_a_fresh_process(tmp_path, job):
    spec = WindowSpec(SHORT, None)
    r = make_runner(spec, 1, "fork")
    try:
        res = r.run(job)
    finally:
        r.close()
    assert res.log, "the schedule should answer some choice non-nominally"
    path = RobotReplay.of(spec, res, None, "pct", 1).save(tmp_path / "r.json")
    out = subprocess.run([sys.executable, "-m", "robot.cli", "replay", path], cwd=ROOT,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stdout + out.stderr
    assert f"reproduced exactly (hash {res.event_hash})" in out.stdout


def test_random_strategy_replays_from_scratch_in_process(tmp_path):
    res = explore_robot(SHORT, runs=2, strategy="random", detectors=None, keep_hashes=True)
    assert not res.failed and len(res.hashes) == 2
    spec = WindowSpec(SHORT, None, strategy="random")
    r = make_runner(spec, 1, "scratch")
    one = r.run(("run", 1, {"seed": 0, "depth": 2, "k": 1, "max_delay_us": 1000}))
    rep = RobotReplay.of(spec, one, None, "random", 1)
    again = RobotReplay.from_json(json.loads(json.dumps(rep.to_json()))).run()
    assert again.reproduced and again.same_hash and one.event_hash == res.hashes[1]


def test_a_version_1_robot_replay_replays_by_index_and_upgrades(tmp_path):
    """Old robot files (absolute global indices) replay the recorded run and upgrade to points."""
    from robot.robot_explore import Booted
    spec = WindowSpec(SHORT, None, strategy="pct")
    b = Booted(spec)
    try:
        res = b.window(("run", 1, PARAMS), private_fs=False)
        index_log = [tuple(e) for e in b.robot.kernel.choice_log]
    finally:
        b.close()
    assert res.log and len(index_log) == len(res.log)
    new = RobotReplay.of(spec, res, None, "pct", 1)
    old = dict(new.to_json(), version=1, log=[list(e) for e in index_log])
    path = tmp_path / "v1.json"
    path.write_text(json.dumps(old))
    rep = load_replay(path)
    assert rep.index_log == index_log and rep.log == []
    assert rep.run().ok
    up = rep.upgraded()
    assert up.log == res.log and up.to_json()["version"] == 2 and up.run().ok


# ---------------------------------------------------------------------- accept rules


def test_known_findings_follow_the_fixes():
    names = {k.name for k in known_accepts(())}
    assert names == {k.name for k in KNOWN_FINDINGS}
    with_fixes = {k.name for k in known_accepts(("h2", "h5"))}
    assert "H2" not in with_fixes and "H5" not in with_fixes and "H7" in with_fixes
    with pytest.raises(ValueError, match="unknown known finding 'H99'"):
        explore_robot(SHORT, runs=1, accept=["H99"])


def test_accepted_findings_are_listed():
    bare = explore_robot(KNOWN, runs=1)
    assert bare.failed and bare.finding is not None  # the faithful robot has known findings
    res = explore_robot(KNOWN, runs=2, accept=["known"])
    assert not res.failed, res
    assert res.accepted and set(res.accepted) <= {k.name for k in KNOWN_FINDINGS}
    assert "accepted: " in str(res) and "nothing" not in str(res).split("accepted: ")[1]


def test_a_plain_accept_rule_is_counted_under_its_pattern():
    res = explore_robot(SHORT, runs=1, accept=["known", Accept("lockset", "*")])
    assert not res.failed


# ---------------------------------------------------------------------- workers


@needs_fork
def test_the_result_does_not_depend_on_the_worker_count():
    t = RobotTarget(after_ms=3000, window_ms=40, check=no_hold_over_500us, profile="shipped")
    kw = dict(runs=12, detectors=None, minimize_failure=False, keep_hashes=True)
    one = explore_robot(t, jobs=1, **kw)
    two = explore_robot(t, jobs=2, **kw)
    assert one.failed and two.failed
    assert (one.runs, one.plan, str(one.finding)) == (two.runs, two.plan, str(two.finding))
    assert one.hashes == two.hashes and two.jobs == 2


# ---------------------------------------------------------------------- robustness


def crash_check(robot) -> bool:
    os.kill(os.getpid(), signal.SIGKILL)
    return True


def hang_check(robot) -> bool:
    time.sleep(120)
    return True


def raising_check(robot) -> bool:
    raise RuntimeError("a bug in the check")


@needs_fork
@pytest.mark.parametrize("check,expect", [(crash_check, "killed by signal SIGKILL"),
                                          (hang_check, "longer than 2 s"),
                                          (raising_check, "RuntimeError: a bug in the check")],
                         ids=["crash", "hang", "raise"])
def test_a_failing_child_is_reported_not_waited_for(check, expect):
    t = RobotTarget(after_ms=4000, window_ms=20, check=check, profile="shipped")
    res = explore_robot(t, runs=3, detectors=None, timeout_s=2.0)
    assert res.failed and res.finding.kind == "child_crash" and res.runs == 1
    assert expect in res.finding.message
    assert res.replay is None and "FAILED" in str(res)


def writes_a_marker(robot) -> bool:
    """Fails if an earlier schedule's LittleFS write is visible (the FS is not per child)."""
    root = _littlefs_of(robot).root
    marker = root / "config" / "marker.txt"
    seen = marker.exists()
    marker.write_text("written by a schedule\n")
    return not seen


@needs_fork
def test_each_child_has_its_own_littlefs():
    t = RobotTarget(after_ms=4000, window_ms=20, check=writes_a_marker, profile="shipped")
    spec = WindowSpec(t, None)
    r = make_runner(spec, 1, "fork")
    try:
        results = [r.run(("plan", ())) for _ in range(3)]
        booted_root = Path(r.booted.robot.fs_root)
        assert not (booted_root / "config" / "marker.txt").exists()
    finally:
        r.close()
    assert all(res.finding is None for res in results), results


# ---------------------------------------------------------------------- the same API


def test_explore_takes_the_robot_through_the_program_api():
    res = explore(SHORT, runs=2, accept=["known"], snapshot="auto")
    assert not res.failed and res.runs == 2 and res.window_choices > 100
    with pytest.raises(TypeError, match="snapshot"):
        explore(lambda: None, runs=1, snapshot="fork")


@race_settings(max_examples=4)
@given(robot_schedules(SHORT))
def test_hypothesis_draws_robot_schedules(schedule):
    res = run_schedule(SHORT, schedule, accept=["known"], replay_dir="")
    assert res.base > 0 and res.end_ms == pytest.approx(SHORT.until_ms)


def test_a_failing_robot_schedule_saves_a_replay(tmp_path):
    from emu.testing import Schedule
    with pytest.raises(ScheduleFailure) as e:
        run_schedule(KNOWN, Schedule(((3, 200),)), replay_dir=str(tmp_path), name="fails")
    assert e.value.replay_path == str(tmp_path / "fails.json")
    rep = load_replay(e.value.replay_path)
    assert isinstance(rep, RobotReplay)
    again = rep.run()
    assert again.reproduced and again.same_hash


# ---------------------------------------------------------------------- command line


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "robot.cli", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)


def test_cli_explores_the_robot():
    out = _cli("explore", "robot", "--after-ms", "4000", "--window-ms", "30", "--runs", "2",
               "--accept", "known", "-q", "-j", "2", "--profile", "shipped")
    assert out.returncode == 0, out.stdout + out.stderr
    assert "no failure in 2 robot schedules" in out.stdout and "accepted: " in out.stdout
    bad = _cli("explore", "robot", "--fix", "h99", "-q")
    assert bad.returncode != 0 and "unknown fix option 'h99'" in bad.stderr


@pytest.mark.slow
def test_cli_saves_and_replays_a_robot_failure(tmp_path):
    fail = _cli("explore", "robot", "--window-ms", "100", "--runs", "2", "-q", "--profile",
                "shipped", "-o",
                str(tmp_path / "f.json"))
    assert fail.returncode == 1 and "replay: bugbot-emu replay" in fail.stdout
    rep = _cli("replay", str(tmp_path / "f.json"))
    assert rep.returncode == 0 and "reproduced exactly" in rep.stdout, rep.stdout + rep.stderr


@needs_fork
def test_the_focus_strategy_measures_its_points_in_the_window():
    spec = WindowSpec(SHORT, None, strategy="focus")
    r = make_runner(spec, 1, "fork")
    try:
        prof = r.run(("profile",))
    finally:
        r.close()
    assert prof.points and all(0 <= i < prof.window_choices for i in prof.points)
    kw = dict(runs=3, strategy="focus", detectors=None, keep_hashes=True)
    forked = explore_robot(SHORT, snapshot="fork", **kw)
    scratch = explore_robot(SHORT, snapshot="scratch", **kw)
    assert forked.hashes == scratch.hashes and len(set(forked.hashes)) >= 2
