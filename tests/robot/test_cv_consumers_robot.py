"""The other CV consumers in the robot: `{"camera":"on","cv":"blob"|"contour"}` makes BlobService or
ContourService the camera consumer, which processes the world's frames while AprilTag output
stops (svc-vision.md section 6); and fix h6 reaches CalibService's serialised tick."""

from __future__ import annotations

from dataclasses import replace

import pytest

from robot.assembly import build_robot
from services.cv_blob_contour import BlobService, ContourService
from services.fixes import FirmwareFixes
from world.scenario import TextCommand, TimelineEntry, default_scenario


@pytest.mark.parametrize("name, cls", [("blob", BlobService), ("contour", ContourService)])
def test_selecting_a_cv_consumer_processes_frames(name: str, cls: type) -> None:
    text = '{"camera":"on","cv":"' + name + '"}'
    sc = replace(default_scenario(), duration_ms=7000,
                 timeline=(TimelineEntry(4000, TextCommand(text)),))
    r = build_robot(sc)
    try:
        r.run(until_ms=7000)
        fw = r.app.firmware
        c = fw.camera.consumer()
        assert isinstance(c, cls) and c.frames >= 20  # 15 fps for about 2.5 s
        assert c is fw.cv_inert[name]
        assert any(f"[{c.LOG}] ready" in line for line in r.kernel.log)
        assert fw.apriltag.stats.frames == 0  # AprilTag never was the consumer with frames
        if cls is BlobService:
            assert c.cache and c.cache[0].area >= 9  # the floor, walls and tags split by Otsu
        else:
            assert c.edge_count > 100 and 0.0 <= c.angle_deg <= 90.0
    finally:
        r.close()


def test_fix_h6_reaches_calib_service() -> None:
    r = build_robot(replace(default_scenario(), duration_ms=100), fixes=FirmwareFixes(h6=True))
    try:
        r.run(until_ms=100)
        assert r.app.firmware.calib.fixes.h6
    finally:
        r.close()
