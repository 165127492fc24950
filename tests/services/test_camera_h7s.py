"""H7's control race and fix h7s: camera control from two tasks at once runs two driver inits
concurrently in the faithful build; with h7s the control mutex serialises them. On the robot the
flag handshake is a data race in the faithful build and none with h7s (and h1)."""

from __future__ import annotations

from typing import Any

import pytest

from emu.detectors import default_detectors
from emu.freertos import vTaskDelay, vTaskDelete, xTaskCreatePinnedToCore
from robot.assembly import build_robot
from services.camera_service import CameraService, OrderedCameraService
from services.fixes import FirmwareFixes
from tests.services.test_camera_service import rig


@pytest.mark.parametrize("h7s", [False, True])
def test_two_tasks_resuming_at_once(h7s: bool) -> None:
    depth = {"now": 0, "max": 0}

    def script(cam: CameraService, at: Any) -> None:
        assert isinstance(cam, OrderedCameraService) == h7s
        assert cam.suspend()
        inner = cam._init

        def counted() -> bool:
            depth["now"] += 1
            depth["max"] = max(depth["max"], depth["now"])
            try:
                return inner()
            finally:
                depth["now"] -= 1
        cam._init = counted  # type: ignore[method-assign]

        def serial(_: Any) -> None:  # the serial shell's camera_on, in loopTask
            cam.resume()
            vTaskDelete(None)
        xTaskCreatePinnedToCore(serial, "loopTask", 8192, None, 1, None, 1)
        vTaskDelay(2)  # the serial resume is inside its init's clock pre-warm now
        cam.resume()  # {"camera":"on"} from async_tcp
        vTaskDelay(1500)
    k, box, _ = rig(script, FirmwareFixes(h7s=h7s), until_ms=4000)
    assert box.get("done"), k.findings
    assert depth["max"] == (1 if h7s else 2)  # two esp_camera_init at once, or one after another


@pytest.mark.parametrize("h7s", [False, True])
def test_flag_handshake_race_on_the_robot(h7s: bool) -> None:
    """The seed scenario turns the camera on at 4 s (async_tcp) after setup's suspend (loopTask)
    and cam's idle reports: plain volatile flags, unordered, in the faithful build."""
    r = build_robot(fixes=FirmwareFixes(h2=True, h1=True, h7s=h7s),
                    monitors=[default_detectors(stop="never")])
    try:
        r.run(until_ms=4500)
        cam = [f.message for f in r.kernel.findings if f.kind in ("race", "lockset")
               and ("'CameraService." in f.message or "'AprilTagService." in f.message)]
        assert bool(cam) != h7s, cam
        assert r.app.firmware.camera.stats.frames > 0  # the camera did come on
    finally:
        r.close()
