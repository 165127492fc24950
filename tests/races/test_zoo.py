"""The bug zoo: each bug is found within its stated runs and shrinks to a minimal schedule;
each correct twin survives 1,000 schedules with no finding."""

from __future__ import annotations

import pytest
from hypothesis import find

from emu.detectors import Accept
from emu.explore import explore
from emu.testing import fails, race_settings, schedules
from tests.races.zoo import ZOO, Bug, Way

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
def test_bug_found_by_hypothesis_and_shrunk(bug: Bug) -> None:
    m = bug.module
    way = bug.hypothesis_way
    kw = {"until_ms": m.UNTIL_MS, "check": getattr(m, "check", None),
          "detectors": "default" if way.detectors else None}
    sched = find(schedules(m.buggy, until_ms=m.UNTIL_MS), lambda s: fails(m.buggy, s, **kw),
                 settings=race_settings(max_examples=300, derandomize=True, database=None))
    assert len(sched) <= 2
    assert len(sched) == bug.hypothesis_plan, f"shrunk to {sched}"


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
def test_correct_twin_survives_random_and_deeper_pct(bug: Bug) -> None:
    m = bug.module
    for strategy, depth in (("random", 2), ("pct", 3)):
        res = explore(m.fixed, runs=3000, strategy=strategy, depth=depth, until_ms=m.UNTIL_MS,
                      check=getattr(m, "check", None), accept=TWIN_ACCEPT.get(bug.name, ()))
        assert not res.failed, f"{strategy}/{depth}: {res}"
