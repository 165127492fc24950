"""run_schedule reports a 1-minimal failing plan, whatever schedule it was handed."""

from __future__ import annotations

import pytest

from emu.choice import Point
from emu.testing import Schedule, ScheduleFailure, fails, run_schedule
from tests.races.zoo import queue_overwrite as qo

TICK = Point("boot", "tick_phase", 0)
CHIME = Point("chime", "delay", 1)  # the chime's next receive


def test_an_extra_hold_is_dropped_from_the_report(tmp_path: object) -> None:
    kw = {"until_ms": qo.UNTIL_MS, "check": qo.check, "detectors": None}
    alone = Schedule(plan=((CHIME, 151),))
    assert fails(qo.buggy, alone, **kw) and not fails(qo.buggy, Schedule(), **kw)
    drawn = Schedule(plan=((TICK, 1), (CHIME, 151)))
    with pytest.raises(ScheduleFailure) as exc:
        run_schedule(qo.buggy, drawn, replay_dir=str(tmp_path), name="qo", **kw)
    assert exc.value.schedule == alone and exc.value.drawn == drawn
    assert "minimized from boot:tick_phase#0=1, chime:delay#1=151" in str(exc.value)


def test_minimize_false_reports_the_schedule_as_run(tmp_path: object) -> None:
    kw = {"until_ms": qo.UNTIL_MS, "check": qo.check, "detectors": None}
    drawn = Schedule(plan=((TICK, 1), (CHIME, 151)))
    with pytest.raises(ScheduleFailure) as exc:
        run_schedule(qo.buggy, drawn, replay_dir="", minimize=False, **kw)
    assert exc.value.schedule == drawn


def test_race_settings_sizes_a_test_for_a_hit_rate() -> None:
    from emu.testing import examples_for, race_settings
    assert examples_for(0.018) == 165 and examples_for(0.002) == 1497
    assert examples_for(0.002, 0.99) == 2301
    assert race_settings(hit_rate=0.002).max_examples == 1497
    assert race_settings(hit_rate=0.5).max_examples == 200  # never below the profile's
    assert race_settings(hit_rate=0.002, max_examples=50).max_examples == 50
    with pytest.raises(ValueError, match="hit_rate"):
        examples_for(0.0)
