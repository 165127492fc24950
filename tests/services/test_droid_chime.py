"""DroidChime: play() never blocks, the chime task plays each cue's tones and colours at the
peripherals with the step timing, cuts short on a new cue, and rate-limits tag chirps."""

from __future__ import annotations

from typing import Any

import pytest

from emu.arduino import delay, millis
from emu.kernel import current_kernel
from services.actuator_service import ActuatorService
from services.board_power_lib import BoardPowerLib
from services.droid_chime import (
    CHIME_CONNECTED,
    CHIME_LOW_BATTERY,
    CHIME_STARTUP,
    SEQUENCES,
    DroidChime,
    tag_chirp,
)
from tests.services.actuator_hw import run_with_actuators

MS = 1_000_000


def chime_and_actuators() -> tuple[DroidChime, ActuatorService]:
    a = ActuatorService()
    p = BoardPowerLib()
    p.begin()
    a.configure_auto_power(True, 1200, 12, p)
    a.begin()
    c = DroidChime()
    assert c.begin(a)
    return c, a


def test_sequence_totals_are_the_specs() -> None:
    totals = {e: sum(s.ms for s in steps) for e, steps in SEQUENCES.items()}
    assert totals == {0: 498, 1: 298, 2: 423, 3: 710, 4: 426, 5: 400, 6: 365, 7: 420}
    assert all(s.rgb == (0, 0, 0) for steps in SEQUENCES.values() for s in steps if s.hz == 0)


@pytest.mark.parametrize("tag, f1, f2, rgb", [
    (0, 262, 330, (255, 0, 0)), (7, 880, 1108, (0, 0, 255)), (15, 3520, 4435, (120, 0, 200)),
])
def test_tag_chirp_steps(tag: int, f1: int, f2: int, rgb: tuple[int, int, int]) -> None:
    a, b = tag_chirp(tag)
    assert (a.hz, a.rgb, a.ms) == (f1, tuple(c >> 1 for c in rgb), 65)
    assert (b.hz, b.rgb, b.ms) == (f2, rgb, 55)


def test_play_returns_at_once_and_the_task_plays_the_startup_cue() -> None:
    def go() -> Any:
        c, a = chime_and_actuators()
        k = current_kernel()
        t0 = k.now_ns
        c.play(CHIME_STARTUP)
        t_play = k.now_ns - t0
        delay(1)
        locked = (a.is_led_locked(millis() + 595), a.is_led_locked(millis() + 600))
        delay(700)
        return c, t_play, locked
    (c, t_play, locked), k, ledc, px = run_with_actuators(go)
    assert t_play < 20_000  # a queue overwrite: no waiting for the 498 ms cue
    assert locked == (True, False)  # 498 + 100 ms from the cue's start
    assert [e for _t, e, _d in c.played] == [CHIME_STARTUP]
    assert c.finished[0][2] == 8  # every step played
    start = c.played[0][0]
    assert (c.finished[0][0] - start) == pytest.approx(498 * MS, abs=2 * MS)
    # the buzzer went through the cue's tones (0 Hz steps: duty 0), then off
    hist = [(t, round(hz), duty) for t, hz, duty, _ in ledc.history[7] if t >= start]
    tones = [hz for _t, hz, duty in hist if duty]
    assert tones == [659, 784, 988, 1319, 988, 1568]
    assert all(duty in (0, 358) for _t, _hz, duty in hist)  # 0.35 x 1023, truncated
    assert ledc.output(7)[1] == 0
    assert px.rgb == (60, 120, 255)  # the LED keeps the last step's colour
    colours = [c_ for t, c_ in px.history if t >= start]
    assert colours[:3] == [(0, 120, 180), (0, 140, 200), (0, 0, 0)]


def test_a_new_cue_cuts_the_playing_one_within_a_slice() -> None:
    def go() -> Any:
        c, _a = chime_and_actuators()
        c.play(CHIME_LOW_BATTERY)
        delay(200)
        c.play(CHIME_CONNECTED)
        delay(400)
        return c
    c, *_ = run_with_actuators(go)
    (t0, e0, _), (t1, e1, _) = c.played
    assert (e0, e1) == (CHIME_LOW_BATTERY, CHIME_CONNECTED)
    cut_at = c.finished[0][0]
    assert c.finished[0][2] == 1  # 140 ms played, cut inside the 110 ms silence
    assert 0 <= t1 - cut_at <= 1 * MS
    assert t1 - t0 <= 211 * MS  # within one 10 ms slice of the play() at 200 ms
    assert c.finished[1][2] == 5


def test_tag_chirps_rate_limited_per_id_and_dropped_when_the_slot_is_taken() -> None:
    def go() -> Any:
        c, _a = chime_and_actuators()
        c.notify_tag_id(3)  # within the first 3 s after boot: ignored
        c.notify_tag_id(20)  # id >= 16: ignored
        delay(3000 - millis())
        c.notify_tag_id(3)
        delay(300)
        c.notify_tag_id(3)  # same id again within 3 s: ignored
        c.notify_tag_id(4)
        c.play(CHIME_CONNECTED)  # overwrites the slot: the pending chirp for 4 is replaced
        c.notify_tag_id(5)  # the slot is taken: dropped (and its timer restarted)
        delay(400)
        return c
    c, *_ = run_with_actuators(go)
    assert [(e, d) for _t, e, d in c.played] == [(8, 3), (1, 0)]
    assert c.tag_ms_[5] > 0
