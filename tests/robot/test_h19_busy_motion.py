"""H19: control_rate_hz above 1000 turns motion's wait into 0 ticks and starves core 1.

firmware-locking.md H19: `1000 / control_rate_hz` ms is 0, so `ulTaskNotifyTake(pdTRUE, 0)`
never blocks and the priority-3 motion task runs pass after pass, giving up core 1 only inside
its bus waits: in 6 s the lidar task (priority 2 on core 1) publishes no ranging frame, so
net_tx's scan pass has no grid to send (measured: 1,863 motion passes, 0 frames; 88 passes and
28 frames at the shipped 50 Hz; 226 passes and 28 frames with the fix).
Fix h19 turns a zero-tick wait into one tick.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from robot.assembly import build_robot
from services.fixes import FirmwareFixes
from services.net.ws_codec import decode_outgoing
from services.net.ws_packets import Scan3DPacket
from tests.config_dirs import key_root


def _run(tmp_path: Path, rate: int, fixes: FirmwareFixes) -> tuple[int, int, int]:
    root = key_root(tmp_path, "motion.cfg", "control_rate_hz", str(rate))
    r = build_robot(fs_root=root, fixes=fixes).run(6000)
    sent = [s.frame for s in r.net.sent_frames() if isinstance(s.frame, bytes)]
    scans = sum(1 for f in sent if isinstance(decode_outgoing(f), Scan3DPacket))
    fw = r.app.firmware
    return fw.lidar.stats.frames, scans, fw.motion.stats.iterations


@pytest.mark.parametrize("rate, fixes, starved", [
    (2000, FirmwareFixes(), True),
    (2000, FirmwareFixes(h19=True), False),
    (50, FirmwareFixes(), False),
])
def test_a_zero_tick_motion_wait_starves_the_lidar(tmp_path, rate, fixes, starved):
    frames, scans, motion_passes = _run(tmp_path, rate, fixes)
    if starved:
        assert frames == 0 and scans == 0
        assert motion_passes > 1_000  # back to back, each pass only as long as its bus writes
    else:
        assert frames > 20 and scans > 0
        assert motion_passes < 500
