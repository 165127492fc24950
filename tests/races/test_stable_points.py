"""Stable choice-point addressing (issue 19 item 11): plans name a choice point by the task,
the kind of point and the task's own n-th such point, so answers are removed and shortened
independently, and every reported plan is 1-minimal."""

from __future__ import annotations

import json
import os

import pytest
from hypothesis import find

from emu.choice import Addresser, Point, point_of
from emu.explore import Replay, RunSpec, explore, minimize
from emu.kernel import Kernel
from emu.replay_file import ReplayFileError
from emu.strategies import Perturb, Plan, Random
from emu.testing import Schedule, ScheduleFailure, fails, race_settings, run_schedule, schedules
from tests.races.deep import rare_window as rw
from tests.races.zoo import lost_update as lu

KW = {"until_ms": rw.UNTIL_MS, "check": rw.check, "detectors": None}
#: pay's scheduling point just before it reads the balance; a 400 µs hold there puts the
#: refund inside its read-write window
PAY = Point("pay", "delay", 1)
#: the logger's first scheduling point: a hold there moves every later global index
LOG = Point("log", "delay", 0)


def _addresses(plan: list[tuple[Point, int]]) -> list[tuple[int, Point]]:
    """(global index, point) of every choice of ``rw.buggy`` under ``plan``."""
    out: list[tuple[int, Point]] = []
    at = [0]

    class SpyAddresser(Addresser):
        def key(self, kind: str, task: object) -> tuple[str, str, int]:
            got = super().key(kind, task)
            out.append((at[0], Point._make(got)))
            return got

    class Spy(Plan):
        def choose(self, kind: str, n: int, task: object, index: int) -> int:
            at[0] = index
            return super().choose(kind, n, task, index)

    Kernel(strategy=Spy(plan, addresser=SpyAddresser())).run(rw.buggy, until_ms=rw.UNTIL_MS)
    return out


def test_a_point_names_a_task_its_kind_and_its_own_count() -> None:
    pts = [p for _, p in _addresses([])]
    assert PAY in pts and LOG in pts
    assert Point("boot", "tick_phase", 0) in pts
    assert any(p.kind == "order" and p.actor in ("pay|refund", "IDLE0|log") for p in pts) or \
        all(p.kind != "order" for p in pts)
    for actor in {p.actor for p in pts}:  # each actor's points of a kind are 0, 1, 2, ...
        for kind in {p.kind for p in pts if p.actor == actor}:
            ns = [p.n for p in pts if p.actor == actor and p.kind == kind]
            assert ns == list(range(len(ns)))
    assert str(PAY) == "pay:delay#1" and point_of("pay:delay#1") == PAY
    assert point_of(["pay", "delay", 1]) == PAY
    for bad in ("pay:delay", "pay-delay#1", ("pay", "hold", 1), ("pay", "delay", -1)):
        with pytest.raises(ValueError, match="choice point"):
            point_of(bad)


def test_holding_one_task_does_not_renumber_another_tasks_points() -> None:
    nominal = _addresses([])
    held = _addresses([(LOG, 300)])
    index = {p: i for i, p in nominal}
    index_held = {p: i for i, p in held}
    # the hold moves pay's global index, not its point
    assert index[PAY] != index_held[PAY]
    assert [p for _, p in nominal if p.actor == "pay"] == [p for _, p in held if p.actor == "pay"]


def test_an_unneeded_answer_is_removed_without_moving_the_needed_one(tmp_path: object) -> None:
    """The issue's failure mode: with global indices, dropping an earlier answer made a later
    one name another choice point, so the shrinker had to keep both."""
    both = Schedule(plan=((LOG, 300), (PAY, 400)))
    assert fails(rw.buggy, both, **KW)
    assert fails(rw.buggy, Schedule(plan=((PAY, 400),)), **KW)
    assert not fails(rw.buggy, Schedule(plan=((LOG, 300),)), **KW)
    # the same run by global index: the needed answer's index is the held run's
    held = dict((p, i) for i, p in _addresses([(LOG, 300)]))
    by_index = Schedule(plan=((dict((p, i) for i, p in _addresses([]))[LOG], 300),
                              (held[PAY], 400)))
    assert fails(rw.buggy, by_index, **KW)
    assert not fails(rw.buggy, Schedule(plan=((held[PAY], 400),)), **KW), \
        "global indices: removing the first answer moves the second to another point"
    with pytest.raises(ScheduleFailure) as exc:
        run_schedule(rw.buggy, both, replay_dir=str(tmp_path), name="both", **KW)
    assert exc.value.schedule.plan == ((PAY, 400),) and exc.value.drawn == both
    assert "minimized from log:delay#0=300, pay:delay#1=400" in str(exc.value)


def test_minimize_reduces_a_long_random_schedule_to_a_1_minimal_plan() -> None:
    spec = RunSpec(rw.buggy, rw.UNTIL_MS, check=rw.check)
    for seed in range(200):
        rec = Plan((), under=Random(seed, p_delay=0.2))
        _, f = spec.run(rec)
        if f is not None and len(rec.log) >= 5:
            break
    else:
        pytest.fail("no random schedule of 5 or more answers failed")
    plan, _ = minimize(spec, rec.log, f)
    assert 1 <= len(plan) < len(rec.log)
    assert spec.run(Plan(plan))[1] is not None
    for j in range(len(plan)):  # 1-minimal: dropping any one answer passes
        assert spec.run(Plan(plan[:j] + plan[j + 1:]))[1] is None
    for j, (p, a) in enumerate(plan):  # and each answer is as short as fails
        if a > 1:
            assert spec.run(Plan(plan[:j] + [(p, a - 1)] + plan[j + 1:]))[1] is None


def test_hypothesis_shrinks_on_points_to_a_single_answer() -> None:
    drawn = find(schedules(rw.buggy, until_ms=rw.UNTIL_MS, mix=False),
                 lambda s: fails(rw.buggy, s, **KW),
                 settings=race_settings(max_examples=300, derandomize=True, database=None))
    assert len(drawn) == 1 and drawn.seed is None
    (p, a), = drawn.plan
    assert p.actor == "pay"
    assert not fails(rw.buggy, Schedule(plan=((p, a - 1),)), **KW)  # shrunk to the shortest


def test_explore_reports_points_and_its_replay_file_holds_them(tmp_path: object) -> None:
    res = explore(lu.buggy, runs=1000, until_ms=lu.UNTIL_MS, check=lu.check, detectors=None)
    assert res.failed and 1 <= len(res.plan) <= 2
    assert all(isinstance(p, Point) for p, _ in res.plan)
    assert str(res.plan[0][0]) in str(res)
    path = res.replay.save(os.path.join(str(tmp_path), "r.json"))
    d = json.load(open(path))
    assert d["version"] == 2
    assert d["log"] == [[p.actor, p.kind, p.n, a] for p, a in res.plan]
    run = Replay.load(path).run()
    assert run.ok, str(run)


def test_version_1_files_replay_by_index_and_upgrade(tmp_path: object) -> None:
    """Old files (global indices) still replay, by index, and upgrade to points."""
    res = explore(lu.buggy, runs=1000, until_ms=lu.UNTIL_MS, check=lu.check, detectors=None,
                  program="tests.races.zoo.lost_update:buggy")
    spec = RunSpec(lu.buggy, lu.UNTIL_MS, check=lu.check)
    k, f = spec.run(Plan(res.plan))
    v1 = dict(res.replay.to_json(), version=1, log=[list(e) for e in k.choice_log])
    path = os.path.join(str(tmp_path), "v1.json")
    with open(path, "w") as fh:
        json.dump(v1, fh)
    old = Replay.load(path)
    assert old.index_log and not old.log
    assert old.run().ok
    assert json.loads(json.dumps(old.to_json()))["version"] == 1  # saved as read
    new = old.upgraded()
    assert new.index_log is None and new.log == res.plan
    assert new.to_json()["version"] == 2 and new.run().ok


def test_a_replay_that_misses_a_point_diverges() -> None:
    strat = Plan([(Point("nobody", "delay", 0), 5)], strict=True)
    Kernel(strategy=strat).run(lu.buggy, until_ms=lu.UNTIL_MS)
    with pytest.raises(Exception, match="reached 0 of the 1 planned choices .not nobody:delay#0"):
        strat.verify()
    big = Plan([(Point("boot", "tick_phase", 0), 5000)], strict=True)
    Kernel(strategy=big).run(lu.buggy, until_ms=lu.UNTIL_MS)
    assert big.diverged and "1000 options" in big.diverged


@pytest.mark.parametrize(("log", "why"), [
    ([["pay", "hold", 0, 5]], "unknown kind"),
    ([["pay", "delay", 0, 0]], "answer >= 1"),
    ([["pay", "delay", 0, 5], ["pay", "delay", 0, 7]], "already answered"),
    ([["", "delay", 0, 5]], "actor"),
    ([[3, "delay", 5]], "actor"),
])
def test_bad_version_2_logs_are_named(log: list, why: str) -> None:
    res = explore(lu.buggy, runs=5, until_ms=lu.UNTIL_MS)
    d = dict(res.replay.to_json(), log=log)
    with pytest.raises(ReplayFileError, match=r"log\[\d\]") as e:
        Replay.from_json(d)
    assert why in str(e.value)


def test_index_plans_stay_a_low_level_tool() -> None:
    """A bare int in a plan is a global choice index (Perturb's form), as before."""
    n = len(_addresses([]))
    s = Perturb([(0, 5000)])
    assert s.choose("order", 2, None, 0) == 1 and s.hits == [(0, "order", 1)]
    assert Schedule(plan=((n + 5, 3),)).strategy().choose("delay", 1001, None, n + 5) == 3
    assert isinstance(Addresser().point("tick_phase", None), Point)
