"""H23: a serial camera_on during a calibration move keeps the motors driven past the move's end.

firmware-locking.md H23: CalibService's move ends are checked in loop() only, and the serial
shell's camera_on runs inside loop (esp_camera_init, ~120 ms here: devices/ov2640.py INIT_NS),
so a camera_on 350 ms into the 400 ms forward move makes the move last until the init ends
(522 ms). Fix h23 hands the camera call to a one-shot task and loop keeps checking the move's
end (402 ms, as without the command).
"""

from __future__ import annotations

from dataclasses import replace

import pytest

from emu.arduino import feed_serial
from robot.assembly import build_robot
from services.calib_service import FWD_MOVE, K_MOVE_MS
from services.fixes import FirmwareFixes
from world.scenario import TextCommand, TimelineEntry, default_scenario

STEP_MS = 1
CAMERA_ON_AFTER_MS = 350  # into the 400 ms move: the init's ~120 ms block spans its end


def _forward_move_ms(fixes: FirmwareFixes, camera_on_during_move: bool) -> float:
    """How long the calibration's forward move lasted, in virtual ms (1 ms resolution)."""
    timeline = (TimelineEntry(4000, TextCommand('{"camera":"on"}')),
                TimelineEntry(4500, TextCommand('{"cmd":"calibrate"}')))
    r = build_robot(replace(default_scenario(), timeline=timeline), fixes=fixes)
    try:
        t = 4500.0
        start = None
        while t < 12000:
            t += STEP_MS
            r.run(until_ms=t)
            calib = r.app.firmware.calib
            if start is None and calib.phase_ == FWD_MOVE:
                start = t
                if camera_on_during_move:
                    feed_serial(r.kernel, "camera_on\n", at_ms=t + CAMERA_ON_AFTER_MS)
            elif start is not None and calib.phase_ != FWD_MOVE:
                return t - start
        raise AssertionError("the forward move did not start and end")
    finally:
        r.close()


@pytest.mark.parametrize("h23", [False, True])
def test_camera_on_in_the_shell_stretches_a_calibration_move(h23):
    fixes = FirmwareFixes(h2=True, h23=h23)
    plain = _forward_move_ms(fixes, camera_on_during_move=False)
    blocked = _forward_move_ms(fixes, camera_on_during_move=True)
    assert K_MOVE_MS <= plain < K_MOVE_MS + 15
    if h23:
        assert blocked < K_MOVE_MS + 15
    else:
        assert blocked > CAMERA_ON_AFTER_MS + 110  # the move ends after the init's ~120 ms
