"""Malformed host frames never crash the robot, and a valid command after them still works."""

from __future__ import annotations

import random

from robot.assembly import HOST_CLIENT, build_robot
from services.fixes import FirmwareFixes
from services.net.ws_codec import encode_vector
from world.scenario import parse_scenario

QUIET = """
name = "bad-frames"
duration_ms = 4000
[drive]
variation = false
"""

GARBAGE: list[bytes | str] = [
    b"", b"\x58", b"\x58\x56", encode_vector(1, 0.5, 0, 0)[:-3], b"\x42\x42" + b"\x00" * 3,
    b"\xff" * 4096, "", "{", '{"camera":', "\x00\x01\x02", '{"vx": "NaN", "cancel": []}',
    "lat" * 1000,
]


def test_garbage_frames_then_a_valid_vector():
    rng = random.Random(7)
    frames = GARBAGE + [bytes(rng.randrange(256) for _ in range(rng.randrange(1, 64)))
                        for _ in range(40)]
    robot = build_robot(parse_scenario(QUIET, "bad-frames"), fixes=FirmwareFixes(h2=True))
    try:
        for i, f in enumerate(frames):
            robot.net.inject(f, HOST_CLIENT, at_ms=2000 + i * 5)
        robot.net.inject(encode_vector(99, 0.4, 0.0, 0.0), HOST_CLIENT, at_ms=3000)
        robot.net.inject(encode_vector(100, 0.0, 0.0, 0.0), HOST_CLIENT, at_ms=3400)
        robot.run(until_ms=2990)
        x0 = robot.world.pose().x_mm
        robot.run(until_ms=4000)
        x1 = robot.world.pose().x_mm
    finally:
        robot.close()
    assert not [f for f in robot.kernel.findings if f.severity == "failure"]
    delivered = [e for e in robot.net.inbox_log if e[1] == "data"]
    assert len(delivered) == len(frames) + 2  # every frame reached async_tcp's queue
    assert x1 - x0 > 20  # the valid forward command after the garbage still drives the robot
