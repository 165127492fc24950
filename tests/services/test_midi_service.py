"""MidiService: the channel/CC mapping, the motion timeout, note and bend on the buzzer, the LED
and servo controllers, polled as loop() does (in one task), with messages from the host end."""

from __future__ import annotations

from typing import Any

import pytest

from emu.arduino import Serial, delay
from emu.kernel import current_kernel
from emu.midi_net import midi_bytes, midi_host
from services.actuator_service import ActuatorService
from services.board_power_lib import BoardPowerLib
from services.midi_service import MidiService, cc_axis, cc_u8, note_hz
from tests.services.actuator_hw import run_with_actuators


class Motion:
    """Records set_command_vec calls with their time."""

    def __init__(self) -> None:
        self.calls: list[tuple[int, tuple[float, float, float]]] = []

    def set_command_vec(self, lon: float, lat: float, rot: float) -> None:
        self.calls.append((current_kernel().now_ns // 1_000_000, (lon, lat, rot)))


def test_value_mappings() -> None:
    assert note_hz(69) == 440 and note_hz(81) == 880 and note_hz(60) == 262
    assert note_hz(69, 8191) == 494 and note_hz(69, -8192) == 392  # +-2 semitones
    assert cc_axis(64) == 0.0 and cc_axis(127) == 1.0 and cc_axis(0) == -1.0
    assert cc_axis(67) == 0.0  # 3/63 = 0.048 < 0.06
    assert cc_axis(68) == pytest.approx(4 / 63, rel=1e-6)
    assert cc_u8(127) == 255 and cc_u8(0) == 0 and cc_u8(64) == 128


@pytest.mark.parametrize("kind, ch, a, b, problem", [
    ("cc", 0, 1, 1, "channel"), ("cc", 17, 1, 1, "channel"), ("note_on", 1, 128, 1, "0..127"),
    ("pitch_bend", 1, 8192, 0, "-8192..8191"), ("sysex", 1, 0, 0, "kind"),
])
def test_bad_messages_are_named(kind: str, ch: int, a: int, b: int, problem: str) -> None:
    with pytest.raises(ValueError, match=problem):
        midi_bytes(kind, ch, a, b)


def _loop(midi: MidiService, until_ms: int) -> None:
    """loop()'s MIDI step every 2 ms until ``until_ms``."""
    while current_kernel().now_ns < until_ms * 1_000_000:
        midi.update()
        delay(2)


def _setup() -> tuple[MidiService, Motion, ActuatorService]:
    a = ActuatorService()
    p = BoardPowerLib()
    p.begin()
    a.configure_auto_power(True, 1200, 12, p)
    a.begin()
    m, mo = MidiService(), Motion()
    assert m.begin(mo, a)
    return m, mo, a


def test_begin_prints_the_three_lines() -> None:
    def go() -> list[str]:
        _setup()
        return list(current_kernel().log)
    log, *_ = run_with_actuators(go)
    assert [line for line in log if line.startswith("[MIDI]")] == [
        "[MIDI] AppleMIDI started",
        "[MIDI] Ch1 buzzer note/vel/pitchbend | Ch2 CC20-22 motion | Ch3 CC30-33 LED | "
        "Ch4 CC40-41 servos",
        "[MIDI] Clean-tone mode: fixed duty + quantized bend"]
    assert Serial is not None


def test_motion_ccs_drive_and_time_out_after_350_ms() -> None:
    def go() -> Motion:
        m, mo, _a = _setup()
        h = midi_host()
        h.inject(midi_bytes("cc", 2, 20, 127), at_ms=100)  # longitudinal full
        h.inject(midi_bytes("cc", 2, 22, 0), at_ms=150)  # rotational -1
        h.inject(midi_bytes("cc", 3, 21, 127), at_ms=160)  # wrong channel: ignored
        h.inject(midi_bytes("cc", 2, 22, 64), at_ms=300)
        _loop(m, 1000)
        return mo
    mo, *_ = run_with_actuators(go)
    (t1, v1), (t2, v2), (t3, v3), (t4, v4) = mo.calls
    assert v1 == (1.0, 0.0, 0.0) and v2 == (1.0, 0.0, -1.0) and v3 == (1.0, 0.0, 0.0)
    assert 100 <= t1 <= 102 and 150 <= t2 <= 152 and 300 <= t3 <= 302
    assert v4 == (0.0, 0.0, 0.0) and 650 <= t4 - t3 + 300 <= 654  # 350 ms after the last CC


def test_notes_and_bend_on_the_buzzer() -> None:
    seen: list[tuple[int, int]] = []

    def go() -> None:
        m, _mo, _a = _setup()
        h = midi_host()
        ledc = current_kernel().hw["ledc"]
        h.inject(midi_bytes("note_on", 1, 69, 100), at_ms=10)
        h.inject(midi_bytes("pitch_bend", 1, 8191), at_ms=20)
        h.inject(midi_bytes("note_off", 1, 60, 0), at_ms=60)  # another note: ignored
        h.inject(midi_bytes("note_on", 1, 69, 0), at_ms=80)  # velocity 0: off
        h.inject(midi_bytes("note_on", 2, 69, 100), at_ms=90)  # channel 2: no note
        for t in (15, 21, 40, 70, 85, 95):
            _loop(m, t)
            hz, duty, _ = ledc.output(7)
            seen.append((round(hz), duty))
    run_with_actuators(go)
    assert seen == [(440, 511), (440, 511), (494, 511), (494, 511), (494, 0), (494, 0)]
    # at 21 ms the bend has arrived but the retune waits for 12 ms since the note started


def test_small_bend_steps_do_not_retune() -> None:
    def go() -> int:
        m, _mo, _a = _setup()
        h = midi_host()
        h.inject(midi_bytes("note_on", 1, 69, 100), at_ms=10)
        h.inject(midi_bytes("pitch_bend", 1, 200), at_ms=50)  # about +1 Hz
        _loop(m, 100)
        return m.sounding_hz
    hz, *_ = run_with_actuators(go)
    assert hz == 440


def test_led_and_servo_controllers() -> None:
    def go() -> Any:
        m, _mo, a = _setup()
        h = midi_host()
        for cc, v in ((30, 127), (31, 64), (32, 0), (33, 64)):
            h.inject(midi_bytes("cc", 1, cc, v), at_ms=10)
        h.inject(midi_bytes("cc", 4, 40, 127), at_ms=10)
        h.inject(midi_bytes("cc", 4, 41, 0), at_ms=10)
        _loop(m, 20)
        return a.led_rgb(), a.state(), m.last_led_activity_ms()
    (rgb, state, led_ms), _k, ledc, px = run_with_actuators(go)
    assert rgb == (255 * 64 // 127, 128 * 64 // 127, 0) == px.rgb
    assert state["servo1_deg"] == 180 and state["servo2_deg"] == 0
    assert ledc.high_us(9) == pytest.approx(128 * 20000 / 1024)
    assert 10 <= led_ms <= 12


def test_h17_the_chimes_closing_buzzer_off_ends_a_held_midi_note() -> None:
    """firmware-locking.md H17: a cue played while a MIDI note is held takes the buzzer over
    and its closing buzzer-off silences the note, which MIDI still counts as sounding."""
    from services.droid_chime import CHIME_CONNECTED, DroidChime

    def go() -> Any:
        m, _mo, a = _setup()
        chime = DroidChime()
        assert chime.begin(a)
        h = midi_host()
        h.inject(midi_bytes("note_on", 1, 69, 100), at_ms=10)
        ledc = current_kernel().hw["ledc"]
        _loop(m, 40)
        before = ledc.output(7)
        chime.play(CHIME_CONNECTED)  # 298 ms
        _loop(m, 400)
        return before, ledc.output(7), m.note
    (before, after, note), *_ = run_with_actuators(go)
    assert round(before[0]) == 440 and before[1] == 511
    assert after[1] == 0 and note == 69  # silent, though the note is still held
