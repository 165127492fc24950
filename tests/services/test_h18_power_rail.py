"""H18 on the robot: loop's auto power gating and the setters of other tasks switch the rail
without a lock, so loop can switch it off right after another task switched it on (or found it
on) for a fresh command or cue.

* A cue after the rail idled off (no client: the tag chirp the cam task queues once the camera
  runs): the chime task switches the rail on and waits the 12 ms settle before it marks its use;
  loop's next pass finds nothing wanting power and switches the rail off under the cue, and
  switches it back on only once the settle ended (its re-init of the PCA9685 then hides H25).
* A command exactly at idle-timeout expiry: loop has decided "not wanted" when a host connects
  and sends a vector (async_tcp preempts it there: a deterministic strategy holds loop 500 us at
  that point); the vector finds the rail on, loop then switches it off under the command, the
  PCA9685 loses its registers and the drive starts only after the re-init.

Fix h18: setters claim the rail (BoardPowerLib.claim_rail, the actuator marks its use first) and
loop switches it off only if no claim came since it started deciding.
"""

from __future__ import annotations

import sys
from dataclasses import replace
from typing import Any

import pytest

from emu.arduino import feed_serial
from emu.choice import Strategy
from robot.actuator_board import actuator_state
from robot.assembly import build_robot
from services.config.robot_config import ROBOT_CONFIG
from services.droid_chime import CHIME_TAG_ID
from services.fixes import FirmwareFixes
from services.net.ws_text import text_vector
from world.scenario import default_scenario

MS = 1_000_000
HOLD_US = 500  # loop held at its rail read: a host connect and a vector land in it
MODE1_SLEEP = 0x10


def _robot(fixes: FirmwareFixes, strategy: Strategy | None = None) -> Any:
    """The default world with no timeline and no host: the rail idles off after the boot."""
    r = build_robot(replace(default_scenario(), timeline=()), fixes=fixes, strategy=strategy)
    r.net.auto_connect.clear()
    rail: list[tuple[float, int]] = []
    r.kernel.pins.add_listener(ROBOT_CONFIG.pins.sys_enable,
                               lambda _p, level, t: rail.append((t / MS, level)))
    motors: list[tuple[float, tuple[float, ...]]] = []
    r.motors.on_change = lambda duties, t: motors.append((t / MS, duties))
    return r, rail, motors


# ---------------------------------------------------------------------- a cue after idle-off


def _chirp_run(fixes: FirmwareFixes) -> dict[str, Any]:
    r, rail, motors = _robot(fixes)
    try:
        feed_serial(r.kernel, "camera_on\n", at_ms=4600)  # the cam task then sees tag 0
        r.run(until_ms=4900)
        fw = r.app.firmware
        assert not fw.power.system_enabled()  # idled off after the startup cue
        t = 4900.0
        tone_ms = None
        while t < 5000 and tone_ms is None:  # when the chirp's first note sounds
            t += 0.01
            r.run(until_ms=t)
            if actuator_state(r.kernel.hw)["buzzer_hz"]:
                tone_ms = t
        r.run(until_ms=5100)
        chirp = next(p for p in fw.chime.played if p[1] == CHIME_TAG_ID)
        # then a host connects and drives: do the motors answer?
        r.net.connect(2, at_ms=5200)
        for i in range(10):
            r.net.inject(text_vector(0.6, 0, 0), 2, at_ms=5300 + 30 * i)
        p0 = r.world.pose()
        r.run(until_ms=5700)
        return {"rail": [e for e in rail if e[0] > 4900], "chirp_ms": chirp[0] / MS,
                "tone_ms": tone_ms, "moved": r.world.pose().x_mm - p0.x_mm,
                "mode1": r.pca9685.regs.values[0]}
    finally:
        r.close()


def test_faithful_loop_cuts_the_rail_under_a_cue_during_its_settle() -> None:
    out = _chirp_run(FirmwareFixes(h2=True))
    (t_on, on), (t_off, off), (t_back, back) = out["rail"][:3]
    assert (on, off, back) == (1, 0, 1)
    assert 0 <= t_on - out["chirp_ms"] < 0.1  # the chime's setter switched the rail on
    assert 1.0 < t_off - t_on < 2.1  # loop's next pass: nothing marked a use yet -> off
    assert 9.5 < t_back - t_off < 11  # off for ~10 ms of the 12 ms settle
    assert out["tone_ms"] is not None and 0 < t_back - out["tone_ms"] < 1  # the note sounds
    # with the rail still off; loop restores it after: a rail peripheral gets no settle at all
    assert out["moved"] > 20  # loop's switch-on re-initialised the PCA9685 (hides H25)


def test_fix_h18_the_rail_stays_on_through_the_settle_and_needs_h25() -> None:
    out = _chirp_run(FirmwareFixes(h2=True, h18=True))
    assert [lvl for _t, lvl in out["rail"][:2]] == [1]  # one switch-on, held through the cue
    assert 0 <= out["rail"][0][0] - out["chirp_ms"] < 0.1
    assert out["tone_ms"] - out["rail"][0][0] > 11.5  # the whole settle with the rail on
    # the faithful flap's accidental re-init is gone: an actuator's switch-on leaves the
    # PCA9685 in its power-on sleep (H25) unless fix h25 signals motion
    assert out["moved"] == 0.0 and out["mode1"] & MODE1_SLEEP
    with_h25 = _chirp_run(FirmwareFixes(h2=True, h18=True, h25=True))
    assert [lvl for _t, lvl in with_h25["rail"][:2]] == [1]
    assert with_h25["moved"] > 20


# ---------------------------------------------------------------------- a command at expiry


class HoldLoopAtRailRead(Strategy):
    """Holds loopTask once, at auto_power's rail read in the pass that has decided "not
    wanted" with the rail on (the idle timeout just expired), and makes a host connect and
    send a drive vector 0.1 and 0.2 ms into the hold (async_tcp, priority 10, preempts loop)."""

    max_delay_us = HOLD_US

    def __init__(self, robot_box: list[Any]) -> None:
        self.box = robot_box
        self.held_ms: float | None = None
        from services.main import Firmware
        code = Firmware.auto_power.__code__
        lines = [i for i, ln in enumerate(_source(Firmware.auto_power), code.co_firstlineno)
                 if "on = p.system_enabled()" in ln]
        assert len(lines) == 1
        self.line = lines[0]
        self.code = code

    def choose(self, kind: str, n: int, task: Any, index: int) -> int:
        if kind != "delay" or self.held_ms is not None or task.name != "loopTask":
            return 0
        f = sys._getframe(1)
        while f is not None and f.f_code is not self.code:
            f = f.f_back
        if f is None or f.f_lineno != self.line or f.f_locals.get("wanted") is not False:
            return 0
        r = self.box[0]
        power = r.app.firmware.power
        if not type(power).system_enabled_.cell(power).peek():  # peek: no access reported
            return 0
        now = r.kernel.now_ns / MS
        self.held_ms = now
        r.net.connect(2, at_ms=now + 0.1)
        for i in range(10):
            r.net.inject(text_vector(0.6, 0, 0), 2, at_ms=now + 0.2 + 30 * i)
        return min(n - 1, HOLD_US)


def _source(fn: Any) -> list[str]:
    import inspect
    return inspect.getsourcelines(fn)[0]


def _expiry_run(fixes: FirmwareFixes) -> dict[str, Any]:
    box: list[Any] = []
    hold = HoldLoopAtRailRead(box)
    r, rail, motors = _robot(fixes, hold)
    box.append(r)
    try:
        r.run(until_ms=3600)
        assert hold.held_ms is not None
        t_cmd = hold.held_ms + 0.2
        fw = r.app.firmware
        assert fw.ws.client_count() == 1 and fw.motion.last_non_zero_cmd_ms_ >= int(t_cmd)
        drive = [t for t, d in motors if t > t_cmd and any(d)]
        return {"t_cmd": t_cmd, "rail": [e for e in rail if e[0] > hold.held_ms - 1],
                "first_drive_ms": drive[0] - t_cmd if drive else None,
                "reinits": fw.motion.stats.reinits}
    finally:
        r.close()


@pytest.mark.parametrize("h18", [False, True])
def test_h18_a_command_at_idle_expiry_and_loops_switch_off(h18: bool) -> None:
    out = _expiry_run(FirmwareFixes(h2=True, h25=True, h18=h18))
    if h18:
        assert out["rail"] == []  # loop saw the claim: the rail stays on
        assert out["first_drive_ms"] is not None and out["first_drive_ms"] < 10
    else:
        (t_off, off), (t_on, on) = out["rail"][:2]
        assert (off, on) == (0, 1)
        assert 0 < t_off - out["t_cmd"] < 1  # switched off under the fresh command ...
        assert 1 < t_on - t_off < 2.1  # ... until loop's next pass
        # the PCA9685 lost its registers with the rail: the drive waits for the re-init
        assert out["first_drive_ms"] is not None and out["first_drive_ms"] > 35


@pytest.mark.parametrize("h18", [False, True])
def test_h18_the_race_detectors_report_the_rail_flag(h18: bool) -> None:
    """The same no-client boot and tag chirp under the robot's detectors: the rail flag is
    written by loopTask and chime and read by motion with no lock; with h18 it never is."""
    from emu.detectors.base import accepted
    from robot.robot_explore import KNOWN_FINDINGS, robot_detectors
    r = build_robot(replace(default_scenario(), timeline=()),
                    fixes=FirmwareFixes(h2=True, h25=True, h18=h18),
                    monitors=[robot_detectors(stop="never")])
    r.net.auto_connect.clear()
    try:
        feed_serial(r.kernel, "camera_on\n", at_ms=4600)
        r.run(until_ms=5000)
        found = [f for f in r.kernel.findings if "'BoardPowerLib." in f.message]
    finally:
        r.close()
    if h18:
        assert not found
    else:
        pairs = {(f.kind, t) for f in found for t in ("loopTask", "chime", "motion")
                 if f"'{t}'" in f.message}
        assert {("race", "chime"), ("race", "motion"), ("race", "loopTask")} <= pairs
        h18_known = next(k for k in KNOWN_FINDINGS if k.name == "H18")
        assert all(accepted(f, h18_known.rules) for f in found)  # classified as H18
