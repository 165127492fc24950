"""The assembled robot's actuators: the UI's text commands and a scenario's MIDI messages reach
the peripherals (servo pulse widths, the buzzer's LEDC frequency, the WS2812's colour), the boot
plays its cues, and MIDI motion controllers drive the robot until their 350 ms timeout."""

from __future__ import annotations

import math

import pytest

from robot.actuator_board import actuator_lines, actuator_state
from robot.assembly import build_robot
from services.droid_chime import CHIME_CONNECTED, CHIME_STARTUP
from services.fixes import FirmwareFixes
from world.scenario import MidiCommand, ScenarioError, parse_scenario

MS = 1_000_000
TICK_US = 20000 / 1024

BASE = """
name = "actuators"
seed = 3
duration_ms = 6000
[robot]
x_mm = 200.0
y_mm = 177.5
yaw_deg = 0.0
[drive]
variation = false
lag = 1.0
"""


def _entry(t_ms: float, **kv: object) -> str:
    body = "\n".join(f"{k} = '{v}'" if isinstance(v, str) else f"{k} = {v}"
                      for k, v in kv.items())  # strings as TOML literal strings
    return f"[[timeline]]\nt_ms = {t_ms}\n{body}\n"


def test_ui_text_commands_at_the_peripherals_and_the_boot_cues() -> None:
    sc = parse_scenario(BASE + "".join((
        _entry(3000, cmd="text", text='{"servo1":0}'),
        _entry(3000, cmd="text", text='{"servo2":180,"buzzer":1000}'),
        _entry(3000, cmd="text", text='{"led":{"r":0,"g":0,"b":255}}'),
        _entry(3400, cmd="text", text='{"buzzer":0}'),
    )))
    r = build_robot(sc)
    try:
        r.run(until_ms=3300)
        fw = r.app.firmware
        st = actuator_state(r.kernel.hw)
        assert st["servo1_us"] == pytest.approx(25 * TICK_US, abs=0.1)  # 500 us -> 25 ticks
        assert st["servo2_us"] == pytest.approx(128 * TICK_US, abs=0.1)  # 2500 us
        assert st["buzzer_hz"] == pytest.approx(1000, abs=0.5)
        assert st["led_rgb"] == (0, 0, 255)
        lines = actuator_lines(r)  # the emulator's summary (not Serial)
        assert "LED (0, 0, 255), buzzer 1000.0 Hz" in lines[0] and "CONNECTED" in lines[1]
        events = [e for _t, e, _d in fw.chime.played]
        assert events[:2] == [CHIME_CONNECTED, CHIME_STARTUP]  # the host connects during setup
        r.run(until_ms=3500)
        assert actuator_state(r.kernel.hw)["buzzer_hz"] == 0.0
        assert not any(line.startswith(("[Act", "[Chime", "[LED")) for line in r.kernel.log)
    finally:
        r.close()


def test_scenario_midi_moves_the_robot_and_stops_after_the_timeout() -> None:
    cc = {"cmd": "midi", "midi": "cc", "channel": 2, "number": 20}
    sc = parse_scenario(BASE + "".join((
        _entry(3000, **cc, value=127),  # full forward
        _entry(3200, **cc, value=127),  # held: the controller repeats it
        _entry(3200, cmd="midi", midi="note_on", channel=1, number=81, value=90),
        _entry(3250, cmd="midi", midi="cc", channel=1, number=32, value=127),
    )))
    r = build_robot(sc, fixes=FirmwareFixes(h2=True))
    try:
        r.run(until_ms=3000)
        p0 = r.world.pose()
        r.run(until_ms=3500)
        moving = r.world.pose()
        assert moving.x_mm - p0.x_mm > 40  # 0.5 s at full command: a few tenths of 500 mm/s
        st = actuator_state(r.kernel.hw)
        assert st["buzzer_hz"] == pytest.approx(880, abs=0.5)
        assert st["led_rgb"][2] == 255
        cmds = [c for c in r.app.firmware.midi.axes]
        assert cmds == [1.0, 0.0, 0.0]
        r.run(until_ms=3600)  # 350 ms after the last CC (3200 ms) the MIDI motion stops
        assert r.app.firmware.midi.motion_active is False
        r.run(until_ms=4200)
        a = r.world.pose()
        r.run(until_ms=5000)
        b = r.world.pose()
        assert math.hypot(b.x_mm - a.x_mm, b.y_mm - a.y_mm) < 2.0
        assert r.app.firmware.midi.messages == 4
    finally:
        r.close()


def test_midi_timeline_entries_are_validated() -> None:
    good = parse_scenario(BASE + _entry(100, cmd="midi", midi="pitch_bend", channel=1, bend=-8192))
    assert good.timeline[0].command == MidiCommand("pitch_bend", 1, bend=-8192)
    for entry, problem in (
        (_entry(100, cmd="midi", midi="cc", channel=0, number=1, value=1), "channel"),
        (_entry(100, cmd="midi", midi="cc", channel=1, number=128, value=1), "number"),
        (_entry(100, cmd="midi", midi="cc", channel=1, number=1), "value"),
        (_entry(100, cmd="midi", midi="note_off", channel=1, number=1, bend=3), "bend"),
        (_entry(100, cmd="midi", midi="pitch_bend", channel=1, bend=9000), "bend"),
        (_entry(100, cmd="midi", midi="sysex", channel=1), "midi"),
        (_entry(100, cmd="midi", channel=1), "midi"),
        (_entry(100, cmd="text", text="x", channel=1), "channel"),
    ):
        with pytest.raises(ScenarioError, match=problem):
            parse_scenario(BASE + entry)


@pytest.mark.parametrize("fix", [False, True])
def test_h25_a_chime_switching_the_rail_on_leaves_the_motors_dead(fix: bool) -> None:
    """After the rail idled off (no client since the startup chime), a client connects between
    loop passes: the CONNECTED chime's first step switches the rail on, loop's gating then finds
    it on and never re-initialises the PCA9685, and the host's drive commands move nothing.
    Fix h25: the actuator's switch-on signals motion, as loop's does."""
    from dataclasses import replace

    from services.net.ws_text import text_vector
    from world.scenario import default_scenario
    sc = replace(default_scenario(), timeline=())
    r = build_robot(sc, fixes=FirmwareFixes(h2=True, h25=fix))
    try:
        r.net.auto_connect.clear()
        r.net.connect(2, at_ms=4501.1)
        for i in range(20):
            r.net.inject(text_vector(0.6, 0, 0), 2, at_ms=4650 + 30 * i)
        r.run(until_ms=4500)
        fw = r.app.firmware
        assert not fw.power.system_enabled()  # idled off 1.2 s after the startup chime
        p0 = r.world.pose()
        r.run(until_ms=5700)
        moved = r.world.pose().x_mm - p0.x_mm
        assert fw.chime.played[-1][1] == CHIME_CONNECTED and fw.power.system_enabled()
        if fix:
            assert moved > 200
        else:
            assert moved == 0.0
            assert r.pca9685.regs.values[0] & 0x10  # MODE1.SLEEP: the power-on state
    finally:
        r.close()


@pytest.mark.parametrize("fix", [False, True])
def test_h17_actuator_state_written_by_three_tasks_without_a_lock(fix: bool) -> None:
    """Boot (loopTask), the CONNECTED/STARTUP cues (chime) and a WebSocket LED/servo command
    (async_tcp) write ActuatorService's state: the lockset detector reports it in the faithful
    build; with fix h17 every operation holds the actuator mutex and nothing is reported."""
    from emu.detectors import default_detectors
    from emu.detectors.base import Accept
    sc = parse_scenario(BASE.replace("duration_ms = 6000", "duration_ms = 3500") + _entry(
        2100, cmd="text", text='{"led":{"r":1,"g":2,"b":3},"servo1":10}'))
    accept = [Accept("race", site=f"services/{f}:*") for f in (
        "net/web_ws.py", "camera_service.py", "main.py", "apriltag_service.py",
        "drivers/bmi270_driver.py", "motion_service.py", "droid_chime.py", "net/ws_text.py")]
    r = build_robot(sc, fixes=FirmwareFixes(h2=True, h17=fix),
                    monitors=[default_detectors(accept=accept)], stop_on="never")
    try:
        r.run(until_ms=3500)
        names = {f.message.split("'")[1] for f in r.kernel.findings
                 if f.kind in ("race", "lockset") and "'ActuatorService." in f.message}
        if fix:
            assert not names
            assert r.app.firmware.actuators.lock_ is not None
        else:
            assert {"ActuatorService.lastUseMs_", "ActuatorService.r_"} <= names
    finally:
        r.close()
