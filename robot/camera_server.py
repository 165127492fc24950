"""Port 81's server task: esp_http_server's ``httpd`` running CameraAPI's handlers in emulation.

One server task (no affinity, priority 5, 8192-byte stack: CameraAPI.cpp:136-157) takes the
requests one at a time, so an open ``/mjpeg`` stream occupies it and every other port-81
request waits (protocol-ws.md section 4). Routes: ``/camera.jpg`` and ``/mjpeg`` (queries
ignored), OPTIONS on both 204, another method on them 405, any other path 404 with ESP-IDF's
default texts. A request arrives as a host input at its virtual time; the client leaving is an
input too, after which a stream's next send fails and the handler ends, as a failed
``httpd_resp_send_chunk`` ends it on the robot. The task is created when the firmware starts
the server (``CameraAPI_begin`` calls the ``httpd_start`` hook this class puts in ``k.hw``),
at boot as on the robot (main.cpp:811), and takes requests only while that server runs.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from emu.esp_system_tasks import socket_traffic
from emu.freertos import portMAX_DELAY, xQueueCreate, xQueueReceive, xQueueSendFromISR
from emu.kernel import Kernel
from services.camera_api import HTTPD_PRIO, HTTPD_STACK, HttpResponse

ROUTES = ("/camera.jpg", "/mjpeg")
BACKLOG = 7  # ESP-IDF's default max_open_sockets
ERR_404 = HttpResponse(404, (("Content-Type", "text/html"),), b"This URI does not exist")
ERR_405 = HttpResponse(405, (("Content-Type", "text/html"),),
                       b"Request method for this URI is not allowed")
ERR_500 = HttpResponse(500, (("Content-Type", "text/html"),),
                       b"Internal Server Error")


@dataclass(frozen=True)
class CameraRequest:
    """One port-81 request: its host id, method and path (with any query)."""

    req_id: int
    method: str
    path: str


class CameraHost:
    """What the server task hands back to the host side (sockets live, digests in a replay)."""

    def reply(self, req_id: int, resp: HttpResponse) -> None:
        """A whole response."""

    def stream_head(self, req_id: int, resp: HttpResponse) -> None:
        """A streamed response's status and headers."""

    def stream_chunk(self, req_id: int, data: bytes) -> None:
        """One piece of a streamed body."""

    def stream_end(self, req_id: int) -> None:
        """The stream loop ended."""

    def refused(self, req_id: int) -> None:
        """No port-81 server in this boot: the connection is refused."""


class CameraHttpd:
    """The emulated port-81 server: request queue, server task, closed clients."""

    def __init__(self, k: Kernel, firmware: Callable[[], Any], host: CameraHost) -> None:
        self.k = k
        self.firmware = firmware
        self.host = host
        self.closed: set[int] = set()
        self.served = 0
        self._boot = -1
        self._queue: Any = None
        self._api: Any = None
        k.hw["httpd_start"] = self.start  # CameraAPI_begin calls it (httpd_start)

    def start(self, api: Any) -> None:
        """Kernel context, from CameraAPI_begin: httpd_start creates the server task."""
        if self._boot == self.k.boot_count and self._api is api:
            return
        self._boot = self.k.boot_count
        self._api = api
        self._queue = xQueueCreate(BACKLOG, 0)
        self._queue.name = "httpd requests"
        self.k.create_task(self._httpd, "httpd", HTTPD_STACK, None, HTTPD_PRIO, None,
                           site="esp_http_server")

    def arrive(self, req: CameraRequest) -> None:
        """Kernel context: a request reaches the chip's port 81."""
        fw = self.firmware()
        api = getattr(fw, "camera_api", None)
        if api is None or not api.running or self._api is not api \
                or self._boot != self.k.boot_count:
            self.host.refused(req.req_id)
            return
        if not xQueueSendFromISR(self._queue, req):
            self.host.refused(req.req_id)  # every socket busy: the connection is not accepted

    def close(self, req_id: int) -> None:
        """Kernel context: the client of ``req_id`` went away."""
        self.closed.add(req_id)

    def _httpd(self, _arg: Any) -> None:
        buf: list = [None]
        api = self._api
        while True:
            xQueueReceive(self._queue, buf, portMAX_DELAY)
            self._serve(api, buf[0])

    def _serve(self, api: Any, req: CameraRequest) -> None:
        rid = req.req_id
        if rid in self.closed:
            return  # the client left while waiting: the reply has nowhere to go
        self.served += 1
        path = req.path.split("?", 1)[0]
        if path not in ROUTES:
            self.host.reply(rid, ERR_404)
        elif req.method == "OPTIONS":
            self.host.reply(rid, api.options())
        elif req.method != "GET":
            self.host.reply(rid, ERR_405)
        elif path == "/camera.jpg":
            resp = api.camera_jpg()
            socket_traffic(self.k, sent=len(resp.body))  # lwIP and Wi-Fi carry the JPEG
            self.host.reply(rid, resp)
        else:
            self._stream(api, rid)

    def _stream(self, api: Any, rid: int) -> None:
        started = [False]

        def start(head: HttpResponse) -> bool:
            started[0] = True
            self.host.stream_head(rid, head)
            return True

        def send(data: bytes) -> bool:
            if rid in self.closed:
                return False
            socket_traffic(self.k, sent=len(data))
            self.host.stream_chunk(rid, data)
            return True
        status = api.mjpeg(send, start)
        if not started[0]:
            self.host.reply(rid, ERR_500 if status == 500 else HttpResponse(status, ()))
        else:
            self.host.stream_end(rid)
