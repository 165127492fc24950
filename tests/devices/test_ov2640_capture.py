"""An OV2640 frame shows the world when the driver handed it out, even if the consumer reads its
pixels later (AprilTagService charges its 20 ms of detection before reading the buffer)."""

from __future__ import annotations

import numpy as np

from devices.ov2640 import FRAME_INTERVAL_NS, OV2640
from world import World


def test_pixels_are_the_world_at_take_time_not_at_the_first_read() -> None:
    w = World.from_default()
    dev = OV2640(w)
    dev.hmirror = True  # as CameraService sets it
    assert dev.init("GRAYSCALE", "QQVGA", 2, 0)
    w.set_motor_duties((1, -1, 1, -1))  # turning in place
    t = dev.t0_ns + 3 * FRAME_INTERVAL_NS
    w.advance_to(t - 40_000_000)
    fb = dev.take(t)  # the world is stepped to t and its camera state kept
    assert fb is not None and dev.frames_rendered == 0  # nothing drawn yet
    at_take = w.camera_frame()
    w.advance_to(t + 20_000_000)  # the consumer's 20 ms of CPU time, the robot still turning
    later = w.camera_frame()
    got = np.frombuffer(fb.buf, np.uint8).reshape(120, 160)
    assert dev.frames_rendered == 1
    assert np.array_equal(got, at_take) and not np.array_equal(got, later)
