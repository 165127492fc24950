"""``bugbot-emu serve``: the emulated robot behind real sockets, paced to the wall clock.

:class:`LiveServer` runs a :class:`robot.live_robot.RobotHost` and three aiohttp servers bound
to ``host`` (127.0.0.1 by default): port 80's routes (``/ws`` WebSocket, one emulated client per
socket; every other request goes to the firmware's routes in ``async_tcp``), port 81's camera
server (requests go to the emulated ``httpd`` task) and, if asked, the debug port (``/truth``,
``/status``). The robot runs in slices between socket events; each input is posted at its
virtual arrival time and, with ``record``, written to a session file. What the firmware sends
goes out as it is produced, through a bounded per-client queue (32 messages, as
ESPAsyncWebServer's; a client whose queue overflows is closed, as the library does). A
socket's bytes reach the firmware as the library sees them, piece by piece per received chunk
(``robot.ws_frames``), so fragments, continuations and frames split across TCP segments get
the firmware's treatment; aiohttp still answers pings and closes. A client the firmware closes
(the oldest, when a ninth connects) gets a close frame.
``run_forever`` runs until stopped (SIGINT/SIGTERM in the CLI) or ``duration_ns``;
:meth:`start_in_thread` runs it on a thread of its own, for tests and scripts. One robot runs
at a time in a process (the kernel's current-kernel slot is process-wide).
"""

from __future__ import annotations

import asyncio
import contextlib
import sys
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from aiohttp import web

from emu.net import Sent
from robot.http_routes import HttpReply
from robot.live_robot import HostInput, HostSink, RobotHost, RunConfig
from robot.pacing import Pacer
from robot.session import SessionWriter
from robot.ws_frames import FrameTap, host_event
from services.camera_api import HttpResponse

WS_QUEUE = 32  # ESPAsyncWebServer's per-client message queue
IDLE_SLEEP_S = 0.002
MAX_BODY = 64 * 1024  # port-80 request bodies larger than this are refused (413)
WS_MAX_MSG = 64 * 1024
CLOSE_OVERFLOW = 1011


@dataclass
class _WsClient:
    ws: web.WebSocketResponse
    queue: asyncio.Queue = field(default_factory=lambda: asyncio.Queue(WS_QUEUE))
    closing: bool = False


class _TappedWebSocket(web.WebSocketResponse):
    """A WebSocketResponse whose received bytes also go, chunk by chunk, to ``on_chunk``."""

    def __init__(self, on_chunk: Callable[[bytes], None], **kw: Any) -> None:
        super().__init__(**kw)
        self._on_chunk = on_chunk

    def _post_start(self, request: Any, protocol: Any, writer: Any) -> None:
        proto = request.protocol
        tail, proto._message_tail = proto._message_tail, b""  # bytes sent with the upgrade
        super()._post_start(request, protocol, writer)
        proto._payload_parser = _Tap(proto._payload_parser, self._on_chunk)
        if tail:
            proto._payload_parser.feed_data(tail)


class _Tap:
    """aiohttp's WebSocket parser, with every received chunk shown to a callback first."""

    def __init__(self, inner: Any, on_chunk: Callable[[bytes], None]) -> None:
        self.inner = inner
        self.on_chunk = on_chunk

    def feed_data(self, data: bytes) -> Any:
        self.on_chunk(bytes(data))
        return self.inner.feed_data(data)

    def feed_eof(self) -> Any:
        return self.inner.feed_eof()


@dataclass
class _CamStream:
    head: asyncio.Future
    chunks: asyncio.Queue = field(default_factory=asyncio.Queue)


@dataclass
class ServeOptions:
    """Where and how to serve."""

    host: str = "127.0.0.1"
    http_port: int = 8080
    camera_port: int = 8081
    debug_port: int | None = None
    speed: float = 1.0
    record: str | None = None
    duration_ns: int | None = None
    fast_boot_ns: int = 0  # run this much virtual time as fast as possible before serving


class LiveServer(HostSink):
    """The live robot: a RobotHost, its sockets, the pacing loop and the session file."""

    def __init__(self, config: RunConfig, options: ServeOptions | None = None,
                 monitors: list[Any] | None = None,
                 log: Callable[[str], None] | None = None) -> None:
        self.config = config
        self.opt = options or ServeOptions()
        self.log = log or (lambda s: print(s, file=sys.stderr, flush=True))
        self.pacer = Pacer(self.opt.speed)
        self.host = RobotHost(config, self, monitors or [])
        self.host.net.on_close = self._fw_closed
        self.session = SessionWriter(self.opt.record, config) if self.opt.record else None
        self.ws_clients: dict[int, _WsClient] = {}
        self.http_waiting: dict[int, asyncio.Future] = {}
        self.cam_waiting: dict[int, _CamStream] = {}
        self.ports: dict[str, int] = {}
        self.results: dict[str, Any] | None = None
        self.overflow_closes = 0
        self._next = {"ws": 0, "http": 0, "cam": 0}
        self._boot = 0
        self._stop: asyncio.Event | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._runners: list[web.AppRunner] = []
        self._thread: threading.Thread | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._closed = False

    # ---- inputs ------------------------------------------------------------------------
    def _id(self, what: str) -> int:
        self._next[what] += 1
        return self._next[what]

    def post(self, kind: str, client: int, data: Any = None) -> None:
        """A host input arrives now: stamp it, record it, post it."""
        now = self.host.now_ns
        inp = HostInput(now, self.pacer.arrival_ns(now), kind, client, data)
        if self.session is not None:
            self.session.write(inp)
        self.host.apply(inp)

    def _run_to(self, t_ns: int) -> None:
        if self.session is not None:
            self.session.run(t_ns)
        self.host.run_to(t_ns)

    # ---- HostSink: what the robot answers -------------------------------------------------
    def ws_sent(self, s: Sent) -> None:
        ids = self.host.net.clients if s.client is None else (s.client,)
        for cid in sorted(ids):
            c = self.ws_clients.get(cid)
            if c is None or c.closing:
                continue
            try:
                c.queue.put_nowait(s.frame)
            except asyncio.QueueFull:
                self.overflow_closes += 1
                self._close_ws(cid, CLOSE_OVERFLOW, b"too many messages queued")

    def _fw_closed(self, client: int) -> None:
        """The firmware closed this client (AsyncWebSocketClient::close)."""
        self._close_ws(client, 1000, b"")

    def ws_refused(self, client: int) -> None:
        self._close_ws(client, 1013, b"robot not accepting connections")

    def http_reply(self, req_id: int, reply: HttpReply) -> None:
        fut = self.http_waiting.pop(req_id, None)
        if fut is not None and not fut.done():
            fut.set_result(reply)

    def http_refused(self, req_id: int) -> None:
        fut = self.http_waiting.pop(req_id, None)
        if fut is not None and not fut.done():
            fut.set_result(None)

    def reply(self, req_id: int, resp: HttpResponse) -> None:
        st = self.cam_waiting.pop(req_id, None)
        if st is not None and not st.head.done():
            st.head.set_result(("reply", resp))

    def stream_head(self, req_id: int, resp: HttpResponse) -> None:
        st = self.cam_waiting.get(req_id)
        if st is not None and not st.head.done():
            st.head.set_result(("stream", resp))

    def stream_chunk(self, req_id: int, data: bytes) -> None:
        st = self.cam_waiting.get(req_id)
        if st is not None:
            st.chunks.put_nowait(data)

    def stream_end(self, req_id: int) -> None:
        st = self.cam_waiting.pop(req_id, None)
        if st is not None:
            st.chunks.put_nowait(None)

    def refused(self, req_id: int) -> None:
        st = self.cam_waiting.pop(req_id, None)
        if st is not None and not st.head.done():
            st.head.set_result(("refused", None))

    # ---- port 80 -----------------------------------------------------------------------
    def _close_ws(self, cid: int, code: int, msg: bytes) -> None:
        c = self.ws_clients.get(cid)
        if c is None or c.closing:
            return
        c.closing = True
        asyncio.ensure_future(c.ws.close(code=code, message=msg))

    async def _ws_writer(self, c: _WsClient) -> None:
        while True:
            frame = await c.queue.get()
            try:
                if isinstance(frame, str):
                    await c.ws.send_str(frame)
                else:
                    await c.ws.send_bytes(frame)
            except (ConnectionError, RuntimeError):
                return

    async def _ws(self, request: web.Request) -> web.StreamResponse:
        if request.headers.get("Upgrade", "").lower() != "websocket":
            return await self._http80(request)  # not an upgrade: the other handlers decide
        cid = self._id("ws")
        tap = FrameTap()
        connected = [False]

        def on_chunk(data: bytes) -> None:
            cl = self.ws_clients.get(cid)
            if not connected[0] or cl is None or cl.closing:
                return
            for piece in tap.feed(data):
                self.post("data", cid, host_event(piece))
        # compress=False: AsyncWebSocket negotiates no extension, so a browser must not deflate
        ws = _TappedWebSocket(on_chunk, autoping=True, max_msg_size=WS_MAX_MSG, compress=False)
        c = self.ws_clients[cid] = _WsClient(ws)
        await ws.prepare(request)
        self.post("connect", cid)
        connected[0] = True
        writer = asyncio.ensure_future(self._ws_writer(c))
        try:
            async for _msg in ws:  # data reaches the robot through the tap; this runs the
                if c.closing:      # library's side: pings, the close handshake, errors
                    break
        finally:
            writer.cancel()
            self.ws_clients.pop(cid, None)
            if self._stop is not None and not self._stop.is_set():
                self.post("disconnect", cid)
        return ws

    async def _http80(self, request: web.Request) -> web.StreamResponse:
        if request.content_length is not None and request.content_length > MAX_BODY:
            return web.Response(status=413, text="request body too large for the emulator")
        body = await request.read()
        rid = self._id("http")
        fut = asyncio.get_running_loop().create_future()
        self.http_waiting[rid] = fut
        self.post("http", rid, {"method": request.method, "path": request.path_qs,
                                "body": body, "content_type": request.content_type})
        reply = await fut
        if reply is None:
            return _refuse(request)
        headers = dict(reply.headers)
        ctype = headers.pop("Content-Type", None)
        resp = web.Response(status=reply.status, body=reply.body, headers=headers)
        if ctype is not None:
            resp.headers["Content-Type"] = ctype
        return resp

    # ---- port 81 -----------------------------------------------------------------------
    async def _http81(self, request: web.Request) -> web.StreamResponse:
        rid = self._id("cam")
        st = _CamStream(asyncio.get_running_loop().create_future())
        self.cam_waiting[rid] = st
        self.post("cam_open", rid, {"method": request.method, "path": request.path_qs})
        try:
            what, resp = await st.head
            if what == "refused":
                return _refuse(request)
            if what == "reply":
                return web.Response(status=resp.status, body=resp.body or None,
                                    headers=_headers(resp))
            out = web.StreamResponse(status=resp.status, headers=_headers(resp))
            out.enable_chunked_encoding()
            await out.prepare(request)
            while True:
                data = await st.chunks.get()
                if data is None:
                    break
                try:
                    await out.write(data)
                except ConnectionError:
                    break  # the client left: the robot's next send fails
            return out
        finally:
            self.cam_waiting.pop(rid, None)
            if self._stop is not None and not self._stop.is_set():
                self.post("cam_close", rid)

    # ---- debug port --------------------------------------------------------------------
    def status(self) -> dict[str, Any]:
        """Virtual time, lag and clients, for the debug port and the shutdown line."""
        k = self.host.k
        now = self.host.now_ns
        return {"t_ms": now / 1e6, "lag_ms": self.pacer.lag_ns(now) / 1e6,
                "max_lag_ms": self.pacer.max_lag_ns / 1e6, "speed": self.pacer.speed,
                "given_up_ms": self.pacer.given_up_ns / 1e6, "reanchors": self.pacer.reanchors,
                "clients": sorted(self.ws_clients), "robot_clients": sorted(self.host.net.clients),
                "camera_requests": sorted(self.cam_waiting), "boots": k.boot_count + 1,
                "inputs": self.host.inputs, "packets": self.host.digest.n_packets,
                "overflow_closes": self.overflow_closes, "ended": bool(k.ended),
                "findings": [str(f).splitlines()[0] for f in k.findings[:20]]}

    async def _truth(self, request: web.Request) -> web.StreamResponse:
        return web.json_response(self.host.truth())

    async def _status(self, request: web.Request) -> web.StreamResponse:
        return web.json_response(self.status())

    # ---- running -----------------------------------------------------------------------
    async def _site(self, app: web.Application, port: int, name: str) -> None:
        runner = web.AppRunner(app, access_log=None, handle_signals=False)
        await runner.setup()
        site = web.TCPSite(runner, self.opt.host, port)
        await site.start()
        self._runners.append(runner)
        sock = site._server.sockets[0]  # type: ignore[union-attr]
        self.ports[name] = int(sock.getsockname()[1])

    async def start(self) -> None:
        """Boot the robot to virtual 0 and open the sockets."""
        self._loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        self._run_to(0)
        if self.opt.fast_boot_ns > 0:
            self._run_to(self.opt.fast_boot_ns)
        a80 = web.Application(client_max_size=MAX_BODY)
        a80.router.add_route("GET", "/ws", self._ws)
        a80.router.add_route("*", "/{tail:.*}", self._http80)
        await self._site(a80, self.opt.http_port, "http")
        a81 = web.Application()
        a81.router.add_route("*", "/{tail:.*}", self._http81)
        await self._site(a81, self.opt.camera_port, "camera")
        if self.opt.debug_port is not None:
            ad = web.Application()
            ad.router.add_get("/truth", self._truth)
            ad.router.add_get("/status", self._status)
            await self._site(ad, self.opt.debug_port, "debug")
        self.pacer.start(self.host.now_ns)

    def urls(self) -> list[str]:
        """What to open, one line each."""
        h = self.opt.host
        p = self.ports
        out = [f"robot UI        http://{h}:{p['http']}/   (config: http://{h}:{p['http']}/config)",
               f"WebSocket       ws://{h}:{p['http']}/ws",
               f"camera          http://{h}:{p['camera']}/mjpeg   http://{h}:{p['camera']}"
               f"/camera.jpg"]
        if "debug" in p:
            out.append(f"debug           http://{h}:{p['debug']}/truth   "
                       f"http://{h}:{p['debug']}/status")
        return out

    async def run_forever(self) -> dict[str, Any]:
        """Pace the robot until stopped; then close everything and return the run's results."""
        assert self._stop is not None
        host = self.host
        try:
            while not self._stop.is_set():
                now = host.now_ns
                to = self.pacer.next_slice_ns(now)
                if self.opt.duration_ns is not None:
                    to = min(to, self.opt.duration_ns)
                if to > now:
                    self._run_to(to)
                self._after_slice()
                if self.opt.duration_ns is not None and host.now_ns >= self.opt.duration_ns:
                    break
                if host.k.ended:
                    self.log("bugbot-emu serve: the robot's run ended: "
                             + ("; ".join(str(f).splitlines()[0] for f in host.k.findings[:3])
                                or "no task left"))
                    break
                line = self.pacer.lag_report(host.now_ns)
                if line:
                    self.log(line)
                caught_up = self.pacer.target_ns() <= host.now_ns
                await asyncio.sleep(IDLE_SLEEP_S if caught_up else 0)
        finally:
            await self._shutdown()
        assert self.results is not None
        return self.results

    def _after_slice(self) -> None:
        k = self.host.k
        if k.boot_count != self._boot:  # the chip restarted: its Wi-Fi and servers went down
            self._boot = k.boot_count
            for cid in sorted(self.ws_clients):
                self._close_ws(cid, 1001, b"robot restarted")
            for rid in sorted(self.cam_waiting):
                st = self.cam_waiting[rid]
                if not st.head.done():
                    st.head.set_result(("refused", None))
                else:
                    st.chunks.put_nowait(None)

    def stop(self) -> None:
        """Ask the loop to stop (thread-safe)."""
        loop, ev = self._loop, self._stop
        if loop is not None and ev is not None and not loop.is_closed():
            with contextlib.suppress(RuntimeError):  # the loop closed meanwhile
                loop.call_soon_threadsafe(ev.set)

    async def _shutdown(self) -> None:
        assert self._stop is not None
        self._stop.set()
        for c in list(self.ws_clients.values()):
            c.closing = True
            with contextlib.suppress(Exception):
                await c.ws.close(code=1001, message=b"server shutting down")
        for st in list(self.cam_waiting.values()):
            if not st.head.done():
                st.head.set_result(("refused", None))
            st.chunks.put_nowait(None)
        for fut in list(self.http_waiting.values()):
            if not fut.done():
                fut.set_result(None)
        for r in self._runners:
            with contextlib.suppress(Exception):
                await r.cleanup()
        self.results = self.host.results()
        if self.session is not None:
            self.session.close(self.results)

    def close(self) -> None:
        """End the robot's tasks, remove its LittleFS copy (in the thread that ran it; once)."""
        if not self._closed:
            self._closed = True
            self.host.close()

    # ---- a thread of its own -----------------------------------------------------------
    def start_in_thread(self, timeout_s: float = 60.0) -> LiveServer:
        """Serve on a background thread; returns when the sockets are open."""
        def main() -> None:
            async def go() -> None:
                await self.start()
                self._ready.set()
                await self.run_forever()
            try:
                asyncio.run(go())
            except BaseException as e:  # reported by join()
                self._error = e
                self._ready.set()
            finally:
                self.close()  # the robot's greenlets belong to this thread
        self._thread = threading.Thread(target=main, name="bugbot-serve", daemon=True)
        self._thread.start()
        if not self._ready.wait(timeout_s):
            raise TimeoutError("the live robot did not start")
        if self._error is not None:
            raise self._error
        return self

    def join(self, timeout_s: float = 60.0) -> dict[str, Any]:
        """Stop the thread's server and wait for it; returns the run's results."""
        self.stop()
        if self._thread is not None:
            self._thread.join(timeout_s)
            if self._thread.is_alive():
                raise TimeoutError("the live robot did not stop")
        if self._error is not None:
            raise self._error
        assert self.results is not None
        return self.results

    def call(self, fn: Callable[[], Any], timeout_s: float = 10.0) -> Any:
        """Run ``fn`` on the server's loop between slices (thread-safe) and return its value."""
        assert self._loop is not None

        async def wrap() -> Any:
            return fn()
        return asyncio.run_coroutine_threadsafe(wrap(), self._loop).result(timeout_s)


def _headers(resp: HttpResponse) -> dict[str, str]:
    """The firmware's headers; aiohttp computes Content-Length (and chunking) itself."""
    return {k: v for k, v in resp.headers if k != "Content-Length"}


def _refuse(request: web.Request) -> web.StreamResponse:
    """The chip had no server: drop the connection without an answer."""
    if request.transport is not None:
        request.transport.close()
    return web.Response(status=503)
