"""The default profile finds rare bugs (issue 19 item 12): a plain ``@given(schedules(...))``
test with the derandomized ``ci`` profile's 200 examples catches a bug that only 1.8 % of the
single (point, hold) perturbations show, and one that only 0.2 % show; the correct twin passes.
"""

from __future__ import annotations

import pytest
from hypothesis import given

from emu.explore import RunSpec
from emu.strategies import Plan
from emu.testing import (
    ScheduleFailure,
    examples_for,
    nominal_points,
    race_settings,
    run_schedule,
    schedules,
)
from tests.races.deep import rare_window as rw
from tests.races.test_zoo import TWIN_ACCEPT
from tests.races.zoo import ZOO


def _test_of(app: object, **kw: object):
    @race_settings()
    @given(schedules(app, until_ms=rw.UNTIL_MS, **kw))
    def prop(schedule: object) -> None:
        run_schedule(app, schedule, until_ms=rw.UNTIL_MS, check=rw.check, detectors=None,
                     replay_dir="")
    return prop


@pytest.mark.parametrize("app", [pytest.param(rw.buggy, id="1.8%"),
                                 pytest.param(rw.rarer, id="0.2%", marks=pytest.mark.slow)])
def test_the_default_profile_finds_a_rare_bug(app: object) -> None:
    assert race_settings().max_examples == 200 and race_settings().derandomize
    with pytest.raises(ScheduleFailure) as exc:
        _test_of(app)()
    s = exc.value.schedule
    assert exc.value.finding.kind == "check" and s.seed is None and len(s) == 1
    (p, _), = s.plan
    assert p.actor == "pay"


def test_the_twin_passes_the_default_profile() -> None:
    _test_of(rw.fixed)()


@pytest.mark.slow
def test_plans_alone_are_drawn_where_the_objects_are_shared() -> None:
    """Half the entries are drawn among the focus points: the rare bug's are among them."""
    nom = nominal_points(rw.rarer, rw.UNTIL_MS)
    assert len(nom.points) > 300 and len(nom.focus) == 3
    assert {p.actor for p in nom.focus} <= {"pay", "refund"}
    with pytest.raises(ScheduleFailure):
        _test_of(rw.rarer, mix=False)()


@pytest.mark.slow
def test_the_programs_hit_rates_are_as_stated() -> None:
    """Over every nominal choice point and a 1..1000 µs grid of holds: 1.8 % and 0.2 %."""
    for app, lo, hi in ((rw.buggy, 0.015, 0.021), (rw.rarer, 0.0015, 0.0030)):
        spec = RunSpec(app, rw.UNTIL_MS, check=rw.check)
        hit = total = 0
        for p in nominal_points(app, rw.UNTIL_MS).points:
            holds = range(1, 1001, 16) if p.kind in ("delay", "tick_phase") else (1,)
            w = 1 if len(holds) > 1 else len(range(1, 1001, 16))
            for h in holds:
                total += w
                hit += w * (spec.run(Plan([(p, h)]))[1] is not None)
        assert lo <= hit / total <= hi, (app, hit / total)
    assert examples_for(0.018) == 165 and examples_for(0.002) == 1497


@pytest.mark.slow
@pytest.mark.parametrize("bug", [pytest.param(b, id=b.name) for b in ZOO])
def test_every_twin_passes_1000_mixed_examples(bug: object) -> None:
    m = bug.module  # type: ignore[attr-defined]

    @race_settings(max_examples=1000)
    @given(schedules(m.fixed, until_ms=m.UNTIL_MS))
    def prop(schedule: object) -> None:
        run_schedule(m.fixed, schedule, until_ms=m.UNTIL_MS, check=getattr(m, "check", None),
                     accept=TWIN_ACCEPT.get(bug.name, ()), fail_on="warning",  # type: ignore
                     replay_dir="")
    prop()
