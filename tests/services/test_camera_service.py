"""CameraService (svc-vision.md section 3) on the emulated OV2640: task, loop, switching, H1, H7."""

from __future__ import annotations

from typing import Any

from devices.ov2640 import FRAME_INTERVAL_NS, OV2640
from emu import Kernel
from emu.freertos import vTaskDelay, vTaskDelete, xTaskCreatePinnedToCore
from services.apriltag_service import AprilTagService
from services.camera_api import BOUNDARY, CameraAPI
from services.camera_service import TASK_CORE, TASK_NAME, TASK_PRIO, TASK_STACK, CameraService
from services.fixes import FirmwareFixes
from world.world import World


class MarkedAprilTag(AprilTagService):
    """AprilTagService that says when `cam` is inside onFrame."""

    def __init__(self) -> None:
        super().__init__()
        self.in_frame = False

    def on_frame(self, fb: Any) -> None:
        self.in_frame = True
        super().on_frame(fb)
        self.in_frame = False


def rig(script: Any, fixes: FirmwareFixes | None = None, until_ms: float = 4000) -> tuple:
    """A kernel with the camera device; `script(cam, at)` runs in an async_tcp-like task."""
    world = World.from_default()
    dev = OV2640(world)
    box: dict[str, Any] = {}

    def app() -> None:
        cam = CameraService(fixes or FirmwareFixes())
        at = MarkedAprilTag()
        at.begin(None, 37.5, 66.0)
        box["cam"], box["at"] = cam, at
        cam.start()

        def ctl(_: Any) -> None:
            script(cam, at)
            box["done"] = True
            vTaskDelete(None)
        xTaskCreatePinnedToCore(ctl, "ctl", 16384, None, 10, None, 1)
        vTaskDelete(None)
    k = Kernel(seed=0, stop_on="never")
    k.hw["camera"] = dev
    k.run(app, until_ms=until_ms)
    return k, box, dev


def test_task_constants_boot_suspend_and_resume():
    assert (TASK_NAME, TASK_STACK, TASK_PRIO, TASK_CORE) == ("cam", 48 * 1024, 1, 0)

    def script(cam: CameraService, at: AprilTagService) -> None:
        cam.set_consumer(at)  # same mode as the default: pointer swap
        assert cam.suspend()  # waits for the task's first idle report at ~600 ms
        vTaskDelay(1000)
        assert at.stats.frames == 0
        assert cam.resume()
        vTaskDelay(1000)
        counts.extend((at.stats.frames, cam.stats.inits))
    counts: list[int] = []
    k, box, dev = rig(script, until_ms=3000)
    assert box.get("done"), k.findings
    log = k.log
    assert log[:2] == ["[ArUco] detector allocated in PSRAM", "[Cam] suspended, XCLK LOW"]
    assert "[Cam] resume called" in log and "[Cam] GRAY 160x120 ready" in log
    i = log.index("[Cam] suspended, XCLK LOW")
    assert k.log_times[i] / 1e6 >= 600  # setup-style suspend stalls until the task's idle
    frames, inits = counts
    assert 11 <= frames <= 14  # 1 s after resume: init, two dropped frames, then 15 fps
    assert inits == 1 and dev.frames_rendered >= frames and not k.findings


def test_no_consumer_renders_nothing_and_stream_flag_idles_the_loop():
    def script(cam: CameraService, at: AprilTagService) -> None:
        cam.set_consumer(None)
        cam.resume()
        vTaskDelay(1000)
        box_frames.append(cam.stats.frames)
        cam.streaming_.set(True)
        vTaskDelay(200)
        n = cam.stats.frames
        vTaskDelay(500)
        box_frames.append(cam.stats.frames - n)
        assert cam.is_idle()
    box_frames: list[int] = []
    k, box, dev = rig(script, until_ms=3000)
    assert box.get("done"), k.findings
    assert box_frames[0] >= 5 and box_frames[1] == 0  # the task starts taking at 600 ms
    assert dev.frames_rendered == 0  # frames nobody reads are never drawn


def test_mjpeg_handler_streams_parts_and_raises_the_flag():
    parts: list[bytes] = []

    def script(cam: CameraService, at: AprilTagService) -> None:
        cam.resume()
        api = CameraAPI(cam)
        api.begin()
        n = [0]

        def send(b: bytes) -> bool:
            parts.append(b)
            n[0] += 1
            assert cam.streaming_.get()
            return n[0] < 12
        assert api.mjpeg(send) == 200
        assert not cam.streaming_.get()
        jpg = api.camera_jpg()
        assert jpg.status == 200 and jpg.body[:2] == b"\xff\xd8"
    k, box, _ = rig(script, until_ms=3000)
    assert box.get("done"), k.findings
    assert parts[0] == f"--{BOUNDARY}\r\n".encode()
    assert parts[1].startswith(b"Content-Type: image/jpeg\r\nContent-Length: ")
    assert parts[2][:2] == b"\xff\xd8" and parts[3] == f"\r\n--{BOUNDARY}\r\n".encode()
    assert "[CameraAPI] MJPEG stream on :81/mjpeg" in k.log


def switch_mid_frame(cam: CameraService, at: MarkedAprilTag) -> None:
    cam.set_consumer(at)
    cam.resume()
    vTaskDelay(600)
    while not at.in_frame:
        vTaskDelay(1)
    cam.set_consumer(None)  # {"camera":"on","cv":"none"} from async_tcp
    vTaskDelay(300)


def test_h1_consumer_switch_frees_the_detector_mid_frame():
    k, box, _ = rig(switch_mid_frame, until_ms=3000)
    assert box.get("done")
    uaf = [f for f in k.findings if f.kind == "use-after-free"]
    assert len(uaf) == 1 and "H1" in uaf[0].message and uaf[0].task == "cam"


def test_h1_fix_waits_for_the_frame_to_finish():
    k, box, _ = rig(switch_mid_frame, FirmwareFixes(h1=True), until_ms=3000)
    assert box.get("done") and not k.findings
    assert box["cam"].consumer() is None and box["at"].detector_.peek() is None


def resume_twice(cam: CameraService, at: AprilTagService) -> None:
    cam.resume()
    vTaskDelay(700)
    cam.resume()  # a second {"camera":"on"}
    vTaskDelay(300)


def test_h7_second_resume_inits_a_live_driver():
    k, box, dev = rig(resume_twice, until_ms=2500)
    assert box.get("done")
    assert [f.kind for f in k.findings] == ["camera"] and "H7" in k.findings[0].message
    assert dev.inits == 2


def test_h7_fix_leaves_a_running_camera_alone():
    k, box, dev = rig(resume_twice, FirmwareFixes(h7=True), until_ms=2500)
    assert box.get("done") and not k.findings and dev.inits == 1


def test_sensor_frame_timing_is_grab_latest():
    dev = OV2640(World.from_default())
    assert dev.init("GRAYSCALE", "QQVGA", 2, 0)
    t = dev.t0_ns + 3 * FRAME_INTERVAL_NS + 5
    fb = dev.take(t)
    assert fb is not None and fb.index == 3  # frames 0..2 were dropped
    assert dev.take(t) is None and dev.next_ready_ns(t) == dev.t0_ns + 4 * FRAME_INTERVAL_NS
    assert not dev.init("GRAYSCALE", "UXGA", 2, 0)
