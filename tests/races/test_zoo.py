"""The bug zoo: each bug is found within its stated runs and shrinks to a minimal schedule;
each correct twin survives 1,000 schedules with no finding."""

from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import replace

import pytest
from hypothesis import find

from emu.detectors import Accept
from emu.explore import explore
from emu.testing import ScheduleFailure, fails, race_settings, run_schedule, schedules
from tests.races.zoo import ZOO, Bug, Way

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

#: Known, accepted findings of the correct twins (a semaphore hand-off is lock-free by design).
TWIN_ACCEPT = {"flag_handoff": [Accept("lockset", "tests/races/zoo/flag_handoff.py:*")]}


def _explore(bug: Bug, way: Way, runs: int, program: str = "buggy", **kw: object):
    m = bug.module
    return explore(getattr(m, program), runs=runs, until_ms=m.UNTIL_MS,
                   check=getattr(m, "check", None),
                   detectors="default" if way.detectors else None, **kw)


def _ways() -> list[object]:
    out = []
    for b in ZOO:
        out.append(pytest.param(b, b.detect, id=f"{b.name}-detect"))
        if b.manifest is not None:
            out.append(pytest.param(b, b.manifest, id=f"{b.name}-manifest"))
    return out


@pytest.mark.parametrize(("bug", "way"), _ways())
def test_bug_found_by_exploration_within_budget(bug: Bug, way: Way) -> None:
    res = _explore(bug, way, way.budget)
    assert res.failed, f"{bug.name}: not found in {way.budget} runs"
    assert res.finding is not None and res.finding.kind == way.kind, str(res.finding)
    assert res.runs <= way.budget
    assert len(res.plan) <= 2, f"minimized schedule too long: {res.plan}"
    if way.kind not in ("check",):
        assert res.finding.sites or res.finding.kind in ("deadlock", "misuse")


@pytest.mark.parametrize("bug", [pytest.param(b, id=b.name) for b in ZOO])
def test_bug_found_by_hypothesis_and_shrunk(bug: Bug, tmp_path: object) -> None:
    """What a user relies on, whatever Hypothesis version shrinks it: the shrunk schedule still
    fails, is 1-minimal (dropping any one hold makes it pass) and replays in a fresh process."""
    m = bug.module
    way = bug.hypothesis_way
    kw = {"until_ms": m.UNTIL_MS, "check": getattr(m, "check", None),
          "detectors": "default" if way.detectors else None}
    drawn = find(schedules(m.buggy, until_ms=m.UNTIL_MS), lambda s: fails(m.buggy, s, **kw),
                 settings=race_settings(max_examples=300, derandomize=True, database=None))
    with pytest.raises(ScheduleFailure) as exc:
        run_schedule(m.buggy, drawn, replay_dir=str(tmp_path), name=bug.name, **kw)
    sched = exc.value.schedule  # what the user is shown and what the replay file holds
    assert 1 <= len(sched) and sched.seed is None  # a plan of points, whatever was drawn
    assert len(sched) <= max(len(drawn), 2) or drawn.seed is not None
    assert fails(m.buggy, sched, **kw), f"reported schedule {sched} does not fail"
    for i in range(len(sched)):
        fewer = replace(sched, plan=sched.plan[:i] + sched.plan[i + 1:])
        assert not fails(m.buggy, fewer, **kw), f"{sched} is not minimal: {fewer} fails too"
    p = subprocess.run([sys.executable, "-m", "robot.cli", "replay", exc.value.replay_path],
                       cwd=str(tmp_path), capture_output=True, text=True, timeout=120,
                       env={**os.environ, "PYTHONPATH": ROOT})
    assert p.returncode == 0, p.stdout + p.stderr
    assert "reproduced exactly" in p.stdout, p.stdout


@pytest.mark.parametrize("bug", [pytest.param(b, id=b.name) for b in ZOO])
def test_correct_twin_survives_1000_schedules(bug: Bug) -> None:
    m = bug.module
    res = explore(m.fixed, runs=1000, until_ms=m.UNTIL_MS, check=getattr(m, "check", None),
                  accept=TWIN_ACCEPT.get(bug.name, ()), fail_on="warning")
    assert not res.failed, str(res)
    assert res.runs == 1000
    assert not res.warnings


@pytest.mark.slow
@pytest.mark.parametrize("bug", [pytest.param(b, id=b.name) for b in ZOO])
def test_correct_twin_survives_every_strategy(bug: Bug) -> None:
    m = bug.module
    for strategy, depth in (("random", 2), ("pct", 2), ("pct", 3), ("focus", 2), ("focus", 3)):
        res = explore(m.fixed, runs=3000, strategy=strategy, depth=depth, until_ms=m.UNTIL_MS,
                      check=getattr(m, "check", None), accept=TWIN_ACCEPT.get(bug.name, ()))
        assert not res.failed, f"{strategy}/{depth}: {res}"
