"""CameraAPI: the port-81 camera HTTP handlers as plain functions a host-side server can call.

protocol-ws.md section 4 and svc-vision.md section 4 (CameraAPI.cpp). The esp_http_server task
itself is transport and belongs to the host side, which `begin` asks to start it (the
`httpd_start` hook in ``k.hw``, as httpd_start creates the server task at boot); these are
the routes' bodies, to be run in the emulated `httpd` task (no affinity, priority 5,
8192-byte stack: `HTTPD_*` below). `/camera.jpg` grabs the newest frame with no lock against
`cam`, encodes it (quality 12) and answers 200 or 500. `/mjpeg` takes the stream mutex (5 s),
raises the global streaming flag (which pauses the capture loop), waits 150 ms and then loops:
grab (none: 5 ms and retry, sending nothing), encode, send the part in <= 8192-byte pieces,
pace to 33 ms; a failed send ends it, lowering the flag. The JPEG conversion's CPU time is the
`camapi.jpeg` cost per frame.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from emu.arduino import Serial, millis
from emu.esp_camera import esp_camera_fb_get, esp_camera_fb_return, frame2jpg
from emu.freertos import (
    pdMS_TO_TICKS,
    pdTRUE,
    vTaskDelay,
    xSemaphoreCreateMutex,
    xSemaphoreGive,
    xSemaphoreTake,
)
from emu.kernel import current_kernel
from services.costs import cost

PORT = 81
HTTPD_STACK = 8192
HTTPD_PRIO = 5
STREAM_MUTEX_MS = 5000
STREAM_SETTLE_MS = 150
FRAME_PERIOD_MS = 33
SEND_PIECE = 8192
NO_FRAME_MS = 5
JPEG_QUALITY = 12
BOUNDARY = "123456789000000000000987654321"
CORS_HEADERS: tuple[tuple[str, str], ...] = (
    ("Access-Control-Allow-Origin", "*"),
    ("Access-Control-Allow-Headers", "*"),
    ("Access-Control-Allow-Methods", "GET,OPTIONS"),
    ("Cache-Control", "no-cache, no-store, must-revalidate"),
    ("Pragma", "no-cache"),
    ("Expires", "0"),
)


@dataclass(frozen=True)
class HttpResponse:
    """A whole response: status, headers, body."""

    status: int
    headers: tuple[tuple[str, str], ...]
    body: bytes = b""


class CameraAPI:
    """The server state (running flag, stream mutex) and the route handlers."""

    def __init__(self, camera: Any) -> None:
        self.camera = camera  # its streaming_ flag is CameraAPI.cpp's global
        self.running = False
        self.cam_mtx: Any = None
        self.frames_sent = 0

    def begin(self, port: int = PORT) -> bool:
        """CameraAPI_begin: idempotent; creates the stream mutex and logs the stream URL."""
        if self.running:
            return True
        self.cam_mtx = xSemaphoreCreateMutex()
        self.running = True
        start = current_kernel().hw.get("httpd_start")  # httpd_start: the host side's server
        if start is not None:  # task is created now, at boot (CameraAPI.cpp:136-157)
            start(self)
        Serial.printf("[CameraAPI] MJPEG stream on :%u/mjpeg\n", port)
        return True

    def end(self) -> None:
        """CameraAPI_end: stop the server."""
        self.running = False

    def options(self) -> HttpResponse:
        """OPTIONS on either route: 204 with the CORS headers."""
        return HttpResponse(204, CORS_HEADERS)

    def camera_jpg(self) -> HttpResponse:
        """GET /camera.jpg: one JPEG of the newest frame, or 500."""
        fb = esp_camera_fb_get()
        if fb is None:
            return HttpResponse(500, CORS_HEADERS)
        cost("camapi.jpeg")
        jpg = frame2jpg(fb, JPEG_QUALITY)
        esp_camera_fb_return(fb)
        if jpg is None:
            return HttpResponse(500, CORS_HEADERS)
        return HttpResponse(200, (("Content-Type", "image/jpeg"),
                                  ("Content-Length", str(len(jpg)))) + CORS_HEADERS, jpg)

    def mjpeg(self, send: Callable[[bytes], bool],
              start: Callable[[HttpResponse], bool] | None = None) -> int:
        """GET /mjpeg: stream until `send` fails; returns the status (500: mutex busy)."""
        if xSemaphoreTake(self.cam_mtx, pdMS_TO_TICKS(STREAM_MUTEX_MS)) != pdTRUE:
            return 500
        head = HttpResponse(200, (("Content-Type",
                                   f"multipart/x-mixed-replace;boundary={BOUNDARY}"),)
                            + CORS_HEADERS + (("Connection", "keep-alive"),))
        if start is not None:
            start(head)
        self.camera.streaming_.set(True)
        vTaskDelay(pdMS_TO_TICKS(STREAM_SETTLE_MS))
        ok = send(f"--{BOUNDARY}\r\n".encode())
        while ok:
            t0 = millis()
            fb = esp_camera_fb_get()
            if fb is None:
                vTaskDelay(pdMS_TO_TICKS(NO_FRAME_MS))
                continue
            cost("camapi.jpeg")
            jpg = frame2jpg(fb, JPEG_QUALITY)
            esp_camera_fb_return(fb)
            if jpg is None:
                continue
            ok = send(f"Content-Type: image/jpeg\r\nContent-Length: {len(jpg)}\r\n\r\n".encode())
            for i in range(0, len(jpg), SEND_PIECE):
                ok = ok and send(jpg[i:i + SEND_PIECE])
            ok = ok and send(f"\r\n--{BOUNDARY}\r\n".encode())
            if ok:
                self.frames_sent += 1
            spent = millis() - t0
            if ok and spent < FRAME_PERIOD_MS:
                vTaskDelay(pdMS_TO_TICKS(FRAME_PERIOD_MS - spent))
        self.camera.streaming_.set(False)
        xSemaphoreGive(self.cam_mtx)
        return 200


__all__ = ["BOUNDARY", "CORS_HEADERS", "CameraAPI", "HttpResponse"]
