"""CameraService: the `cam` capture task, consumer switching, suspend/resume, the stream interlock.

svc-vision.md section 3 (CameraService.cpp). Task `cam`: core 0, priority 1, 48 KiB PSRAM stack;
600 ms start delay, then wait while a sleep is requested, init if nobody did (a failure parks the
task for good), and loop: paused (sleep request or an open MJPEG stream) -> idle, 50 ms; not
initialised -> retry init every 1 s; else take the newest frame (the driver may block up to 4 s),
drop it if a pause arrived meanwhile or its size is not the expected one, hand it to the consumer
(`on_frame`, synchronous), give it back, 1 ms. With no consumer the frame is taken and given back
untouched: its pixels are never rendered.

`set_consumer` runs in the caller's task: same mode -> pointer swap, then the old consumer's
`on_deactivate` and the new one's `on_activate` at once (H1: `cam` may be inside the old
consumer's `on_frame`); another mode -> no consumer, pause and wait for idle (10 ms polls, at most
5 s, then proceeds anyway), deinit, init in the new mode, new consumer, activate, and the pause
request cleared. `suspend` pauses, waits for idle, soft-resets the sensor and deinits; `resume`
inits (not guarded against a running driver, H7). The flags are plain volatile data, instrumented.
Fix options: h1 (a same-mode switch pauses the task and waits for idle before the swap), h7
(resume does nothing when the camera already runs), h7s (``OrderedCameraService``: the control
calls serialised on a mutex, the flags std::atomic so the hand-off is ordered, and the idle flag
cleared before a pause is requested, so a stale idle from an earlier pause is never taken), h22
(``CameraControlTask``: the WebSocket's camera commands run in a queue-fed task, not async_tcp).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from emu.arduino import LOW, OUTPUT, Serial, digitalWrite, pinMode
from emu.esp_camera import (
    ESP_OK,
    FRAMESIZE_QQVGA,
    PIXFORMAT_GRAYSCALE,
    camera_config_t,
    esp_camera_deinit,
    esp_camera_fb_get,
    esp_camera_fb_return,
    esp_camera_init,
    esp_camera_sensor_get,
)
from emu.freertos import (
    pdMS_TO_TICKS,
    pdTRUE,
    portMAX_DELAY,
    vTaskDelay,
    vTaskSuspend,
    xQueueCreate,
    xQueueReceive,
    xQueueSend,
    xSemaphoreCreateMutex,
    xSemaphoreGive,
    xSemaphoreTake,
    xTaskCreatePinnedToCore,
)
from emu.shared import Shared, shared_field
from services.costs import cost
from services.fixes import FAITHFUL, FirmwareFixes
from services.util.task_util import STACK_KB, CreateTaskPSRAM
from services.util.volatile import atomic_field

TASK_NAME = "cam"
TASK_STACK = STACK_KB(48)
TASK_PRIO = 1
TASK_CORE = 0
START_DELAY_MS = 600
PAUSE_POLL_MS = 50
RETRY_INIT_MS = 1000
NO_FRAME_MS = 5
FRAME_YIELD_MS = 1
IDLE_POLL_MS = 10
IDLE_POLLS = 500
CLOCK_PREWARM_MS = 50
XCLK_PIN = 10
COM7_BANK_REG = 0x112
COM7_SRST = 0x80
FRAME_DIMS = {"QQVGA": (160, 120), "QVGA": (320, 240), "VGA": (640, 480), "SVGA": (800, 600)}
MODE_NAMES = {"GRAYSCALE": "GRAY", "RGB565": "RGB565"}
DEFAULT_MODE = (PIXFORMAT_GRAYSCALE, FRAMESIZE_QQVGA)
WS_CTL_NAME, WS_CTL_STACK, WS_CTL_PRIO, WS_CTL_CORE = "ws_cam_ctl", 4096, 1, 1  # fix h22
WS_CTL_DEPTH = 4  # fix h22: camera commands queued for ws_cam_ctl (a full queue drops one)


@dataclass
class CameraStats:
    """Test-side counters (not firmware state)."""

    frames: int = 0
    delivered: int = 0
    dropped_paused: int = 0
    dropped_size: int = 0
    no_frame: int = 0
    inits: int = 0


class CameraControlTask:
    """Fix h22: the WebSocket's camera commands run in order in a ``ws_cam_ctl`` task (priority
    1, core 1, created at the first command) fed by a queue, so async_tcp never waits in
    suspend/resume/setConsumer (init ~170 ms, idle waits up to 5 s) and later events go on."""

    def __init__(self) -> None:
        self.q_: Any = None  # written and read by async_tcp only

    def post(self, job: Callable[[], None]) -> bool:
        """Queue ``job`` (async_tcp); False when the queue is full (the command is dropped)."""
        if self.q_ is None:
            self.q_ = xQueueCreate(WS_CTL_DEPTH, 4)
            xTaskCreatePinnedToCore(self._task, WS_CTL_NAME, WS_CTL_STACK, self.q_, WS_CTL_PRIO,
                                    None, WS_CTL_CORE)
        return xQueueSend(self.q_, job, 0) == pdTRUE

    @staticmethod
    def _task(q: Any) -> None:
        job: list[Any] = [None]
        while True:
            if xQueueReceive(q, job, portMAX_DELAY) == pdTRUE:
                job[0]()


class CameraService:
    """The capture task and its control API (CameraService.h)."""

    sleep_requested_ = shared_field(False, name="CameraService.sleepRequested_")
    idle_ = shared_field(False, name="CameraService.idle_")
    inited_ = shared_field(False, name="CameraService.inited_")

    def __new__(cls, fixes: FirmwareFixes = FAITHFUL) -> CameraService:
        """Fix h7s builds the ordered, serialised variant."""
        if cls is CameraService and fixes.h7s:
            cls = OrderedCameraService
        return super().__new__(cls)

    def __init__(self, fixes: FirmwareFixes = FAITHFUL) -> None:
        self.fixes = fixes
        self.consumer_: Shared[Any] = Shared("CameraService.consumer_", None)  # std::atomic
        # CameraAPI's global "an MJPEG stream is open" flag (CameraAPI.cpp:13), one per boot
        self.streaming_: Shared[bool] = Shared("CameraAPI.s_streaming", False)
        self.mode = DEFAULT_MODE
        self.exp_w, self.exp_h = FRAME_DIMS["QQVGA"]
        self.task: Any = None
        self.ws_ctl = CameraControlTask()  # fix h22 only
        self.stats = CameraStats()

    # ---- start ----------------------------------------------------------------------------
    def start(self) -> bool:
        """Create `cam` (48 KiB PSRAM, priority 1, core 0)."""
        out: list[Any] = [None]
        ok = CreateTaskPSRAM(self._task, TASK_NAME, TASK_STACK, None, TASK_PRIO, TASK_CORE, out)
        self.task = out[0]
        if not ok:
            Serial.println("[Cam] task create FAILED")
        return ok

    # ---- driver init ----------------------------------------------------------------------
    def _init(self) -> bool:
        """Clock pre-warm, esp_camera_init in the current mode, sensor settings (section 3.2)."""
        vTaskDelay(pdMS_TO_TICKS(CLOCK_PREWARM_MS))
        fmt, size = self.mode
        cfg = camera_config_t(pixel_format=fmt, frame_size=size, jpeg_quality=12, fb_count=2)
        self.stats.inits += 1
        if esp_camera_init(cfg) != ESP_OK:
            Serial.println("[Cam] init failed")
            return False
        s = esp_camera_sensor_get()
        if s is not None:
            s.set_hmirror(1)
            s.set_contrast(2)
            s.set_sharpness(2)
            s.set_exposure_ctrl(0)
            s.set_gain_ctrl(0)
        self.exp_w, self.exp_h = FRAME_DIMS.get(size, (160, 120))
        Serial.printf("[Cam] %s %dx%d ready\n", MODE_NAMES.get(fmt, "OTHER"), self.exp_w,
                      self.exp_h)
        return True

    # ---- the task -------------------------------------------------------------------------
    def _task(self, _arg: Any) -> None:
        vTaskDelay(pdMS_TO_TICKS(START_DELAY_MS))
        while self.sleep_requested_:
            self.idle_ = True
            vTaskDelay(pdMS_TO_TICKS(PAUSE_POLL_MS))
        self.idle_ = False
        if not self.inited_:
            if self._init():
                self.inited_ = True
            else:
                self.idle_ = True
                vTaskSuspend(None)  # parked for good (defect 4 of section 12)
        st = self.stats
        while True:
            if self.sleep_requested_ or self.streaming_.get():
                self.idle_ = True
                vTaskDelay(pdMS_TO_TICKS(PAUSE_POLL_MS))
                continue
            if not self.inited_:
                self.idle_ = True
                Serial.println("[Cam] retrying camera init...")
                if self._init():
                    self.inited_ = True
                    Serial.println("[Cam] retry init OK")
                else:
                    vTaskDelay(pdMS_TO_TICKS(RETRY_INIT_MS))
                continue
            self.idle_ = False
            fb = esp_camera_fb_get()
            if self.sleep_requested_:
                if fb is not None:
                    esp_camera_fb_return(fb)
                st.dropped_paused += 1
                self.idle_ = True
                continue
            if fb is None:
                st.no_frame += 1
                vTaskDelay(pdMS_TO_TICKS(NO_FRAME_MS))
                continue
            st.frames += 1
            if fb.width != self.exp_w or fb.height != self.exp_h:
                esp_camera_fb_return(fb)
                st.dropped_size += 1
                vTaskDelay(pdMS_TO_TICKS(NO_FRAME_MS))
                continue
            cost("cam.frame")
            c = self.consumer_.get()
            if c is not None:
                st.delivered += 1
                c.on_frame(fb)
            esp_camera_fb_return(fb)
            vTaskDelay(pdMS_TO_TICKS(FRAME_YIELD_MS))

    # ---- control (caller's task) ----------------------------------------------------------
    def _wait_idle(self) -> bool:
        for _ in range(IDLE_POLLS):
            if self.idle_:
                return True
            vTaskDelay(pdMS_TO_TICKS(IDLE_POLL_MS))
        return bool(self.idle_)

    def set_consumer(self, nxt: Any) -> None:
        """Switch the CV consumer (section 3.4); None means no consumer."""
        mode = nxt.camera_mode() if nxt is not None else DEFAULT_MODE
        if mode == self.mode:
            if self.fixes.h1:  # fix h1: no swap while `cam` is inside onFrame
                was = self.sleep_requested_
                self.sleep_requested_ = True
                self._wait_idle()
                prev = self.consumer_.get()
                self.consumer_.set(nxt)
                if prev is not None:
                    prev.on_deactivate()
                if nxt is not None:
                    nxt.on_activate()
                self.sleep_requested_ = was
                return
            prev = self.consumer_.get()
            self.consumer_.set(nxt)
            if prev is not None:
                prev.on_deactivate()
            if nxt is not None:
                nxt.on_activate()
            return
        prev = self.consumer_.get()
        self.consumer_.set(None)
        self.sleep_requested_ = True
        self._wait_idle()
        if prev is not None:
            prev.on_deactivate()
        self.mode = mode
        esp_camera_deinit()
        self.inited_ = False
        if self._init():
            self.inited_ = True
        else:
            Serial.println("[Cam] setConsumer: reinit failed!")
        self.consumer_.set(nxt)
        if nxt is not None:
            nxt.on_activate()
        self.sleep_requested_ = False

    def consumer(self) -> Any:
        """The current consumer (None: frames are captured and discarded)."""
        return self.consumer_.get()

    def suspend(self) -> bool:
        """Pause, wait for idle, soft-reset the sensor, deinit, XCLK pin low (section 3.5)."""
        self.sleep_requested_ = True
        idle = self._wait_idle()
        if not idle and self.inited_:
            Serial.println("[Cam] suspend: task did not go idle -- aborting deinit")
            return False
        if self.inited_:
            s = esp_camera_sensor_get()
            if s is not None:
                Serial.printf("[Cam] OV2640 (PID=0x%02X) COM7_SRST -> XCLK off\n", s.pid)
                s.set_reg(COM7_BANK_REG, 0xFF, COM7_SRST)
            esp_camera_deinit()
        self.inited_ = False
        pinMode(XCLK_PIN, OUTPUT)
        digitalWrite(XCLK_PIN, LOW)
        Serial.println("[Cam] suspended, XCLK LOW")
        return True

    def resume(self) -> bool:
        """Init in the current mode; on success mark initialised and clear the pause."""
        Serial.println("[Cam] resume called")
        if self.fixes.h7 and self.inited_:  # fix h7: a running camera is left alone
            self.sleep_requested_ = False
            return True
        ok = self._init()
        if ok:
            self.inited_ = True
            self.sleep_requested_ = False
        return ok

    def request_sleep(self) -> None:
        """Set the pause flag."""
        self.sleep_requested_ = True

    def wake_up(self) -> None:
        """Clear the pause flag."""
        self.sleep_requested_ = False

    def is_idle(self) -> bool:
        """The capture loop's idle flag."""
        return bool(self.idle_)



class OrderedCameraService(CameraService):
    """Fix h7s (H7): the control calls (set_consumer, suspend, resume) take a control mutex, so
    callers in three tasks cannot deinit and init the driver concurrently; the pause, idle and
    initialised flags are std::atomic (a store releases what the task did before it, a load
    acquires it), so what the caller or ``cam`` wrote before a flag change is ordered before
    what the other does after seeing it; a pause request first clears the idle flag, so the
    caller waits for an idle the task reports after seeing this request."""

    sleep_requested_ = atomic_field(False, name="CameraService.sleepRequested_")
    idle_ = atomic_field(False, name="CameraService.idle_")
    inited_ = atomic_field(False, name="CameraService.inited_")

    def __init__(self, fixes: FirmwareFixes = FAITHFUL) -> None:
        super().__init__(fixes)
        self.ctl_mtx_: Any = xSemaphoreCreateMutex()

    def _lock(self) -> None:
        xSemaphoreTake(self.ctl_mtx_, portMAX_DELAY)

    def _unlock(self) -> None:
        xSemaphoreGive(self.ctl_mtx_)

    def set_consumer(self, nxt: Any) -> None:
        self._lock()
        try:
            self.idle_ = False  # any wait for idle below sees one reported after this call
            super().set_consumer(nxt)
        finally:
            self._unlock()

    def suspend(self) -> bool:
        self._lock()
        try:
            self.idle_ = False
            return super().suspend()
        finally:
            self._unlock()

    def resume(self) -> bool:
        self._lock()
        try:
            return super().resume()
        finally:
            self._unlock()
