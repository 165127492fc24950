"""The esp32-camera driver API (esp_camera.h, img_converters.h) as firmware code calls it.

`esp_camera_init(config)` starts the sensor found in ``k.hw["camera"]`` (no sensor: an error,
as a board without the module; the sensor says how long its init takes, ``init_ns``);
`esp_camera_fb_get()` blocks the calling task (an I/O wait)
until the grab-latest queue has a frame, up to the driver's 4 s timeout; `esp_camera_fb_return`
gives a buffer back; `esp_camera_sensor_get()` returns the sensor control block (mirror,
contrast, sharpness, exposure/gain automation, raw register writes); `frame2jpg` is the
library's software JPEG encoder (OpenCV here), whose CPU time the caller declares.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from emu.kernel import current_kernel

ESP_OK = 0
ESP_FAIL = -1
ESP_ERR_NOT_FOUND = 0x105
ESP_ERR_INVALID_STATE = 0x103
PIXFORMAT_GRAYSCALE, PIXFORMAT_RGB565, PIXFORMAT_JPEG = "GRAYSCALE", "RGB565", "JPEG"
FRAMESIZE_QQVGA, FRAMESIZE_QVGA, FRAMESIZE_VGA, FRAMESIZE_SVGA = "QQVGA", "QVGA", "VGA", "SVGA"
CAMERA_GRAB_LATEST = "latest"
CAMERA_FB_IN_PSRAM = "psram"
FB_GET_TIMEOUT_NS = 4_000_000_000


@dataclass
class camera_config_t:  # noqa: N801 - the C struct's name
    """The fields of camera_config_t that CameraService sets (pins kept for the record)."""

    pixel_format: str = PIXFORMAT_GRAYSCALE
    frame_size: str = FRAMESIZE_QQVGA
    jpeg_quality: int = 12
    fb_count: int = 2
    fb_location: str = CAMERA_FB_IN_PSRAM
    grab_mode: str = CAMERA_GRAB_LATEST
    xclk_freq_hz: int = 24_000_000
    pin_xclk: int = 10
    pin_sccb_sda: int = 40
    pin_sccb_scl: int = 39
    ledc_timer: int = 1
    ledc_channel: int = 2


class sensor_t:  # noqa: N801 - the C struct's name
    """The sensor control block: the setters the firmware calls, and the sensor id."""

    def __init__(self, dev: Any) -> None:
        self._dev = dev
        self.pid = dev.pid
        self.settings: dict[str, int] = {}

    def set_hmirror(self, on: int) -> int:
        self._dev.hmirror = bool(on)
        self.settings["hmirror"] = int(on)
        return 0

    def set_vflip(self, on: int) -> int:
        self.settings["vflip"] = int(on)
        return 0

    def set_contrast(self, v: int) -> int:
        self.settings["contrast"] = int(v)
        return 0

    def set_sharpness(self, v: int) -> int:
        self.settings["sharpness"] = int(v)
        return 0

    def set_exposure_ctrl(self, on: int) -> int:
        self.settings["aec"] = int(on)
        return 0

    def set_gain_ctrl(self, on: int) -> int:
        self.settings["agc"] = int(on)
        return 0

    def set_reg(self, reg: int, mask: int, value: int) -> int:
        return int(self._dev.set_reg(reg, mask, value))


def _dev() -> Any:
    return current_kernel().hw.get("camera")


def esp_camera_init(config: camera_config_t) -> int:
    """Probe the sensor and start streaming (blocks for the init time); ESP_OK or an error."""
    k = current_kernel()
    dev = k.hw.get("camera")
    if dev is None:
        return ESP_ERR_NOT_FOUND
    if dev.initialised:
        k.report("camera", "esp_camera_init on a running camera driver (CameraService::resume "
                 "does not check that the camera already runs, firmware-locking.md H7)")
    k.block_ns(dev.init_ns, "io", dev)
    ok = dev.init(config.pixel_format, config.frame_size, config.fb_count, k.now_ns)
    return ESP_OK if ok else ESP_FAIL


def esp_camera_deinit() -> int:
    """Stop the driver and free its buffers."""
    dev = _dev()
    if dev is None or not dev.initialised:
        return ESP_ERR_INVALID_STATE
    dev.deinit()
    return ESP_OK


def esp_camera_fb_get() -> Any:
    """The newest frame buffer (waits for one, at most 4 s); None on timeout or no driver."""
    k = current_kernel()
    dev = k.hw.get("camera")
    if dev is None:
        return None
    deadline = k.now_ns + FB_GET_TIMEOUT_NS
    while True:
        ready = dev.next_ready_ns(k.now_ns)
        if ready is None or ready > deadline:
            k.block_ns(deadline - k.now_ns, "io", dev)
            return dev.take(k.now_ns)
        if ready > k.now_ns:
            k.block_ns(ready - k.now_ns, "io", dev)
        fb = dev.take(k.now_ns)
        if fb is not None:
            return fb


def esp_camera_fb_return(fb: Any) -> None:
    """Give a frame buffer back to the driver."""
    dev = _dev()
    if dev is not None and fb is not None:
        dev.give_back(fb)


def esp_camera_sensor_get() -> sensor_t | None:
    """The sensor control block, or None without an initialised driver."""
    dev = _dev()
    if dev is None or not dev.initialised:
        return None
    return sensor_t(dev)


def frame2jpg(fb: Any, quality: int) -> bytes | None:
    """Software JPEG encoding of a grayscale frame (quality 1..100); None on failure."""
    import cv2
    import numpy as np
    if fb.format != PIXFORMAT_GRAYSCALE:
        return None
    img = np.frombuffer(fb.buf, np.uint8).reshape(fb.height, fb.width)
    ok, out = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    return out.tobytes() if ok else None
