"""The robot's network seen from both sides: an in-process endpoint and the ``async_tcp`` task.

Host side (tests, the scenario timeline, the host server): ``net.connect(client)``,
``net.inject(frame, client)`` and ``net.disconnect(client)`` deliver events at a virtual time;
``net.outbox`` holds every frame the robot sent, with its time and recipient. Robot side
(firmware ports, through :func:`async_server`): an AsyncTCP-like server whose callbacks run in
the ``async_tcp`` task (core 1, priority 10, 16 KiB, 64-event queue), as on the robot.

With ``system_tasks`` (the default) the server's start also starts the Wi-Fi driver's and lwIP's
tasks (emu/esp_system_tasks.py): a host frame then reaches ``async_tcp``'s queue only after
``wifi`` and ``tcpip`` have processed its segments, and every frame the robot sends costs them
CPU too.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from emu.board import board_device
from emu.esp_system_tasks import KEY as _SYSTASKS
from emu.esp_system_tasks import EspSystemTasks, ws_segments
from emu.kernel import Kernel

ASYNC_TCP_PRIORITY = 10
ASYNC_TCP_CORE = 1
ASYNC_TCP_STACK = 16384
ASYNC_TCP_QUEUE = 64

#: Event kinds delivered to the server's handler.
EVENT_KINDS = ("connect", "disconnect", "data")


@dataclass(frozen=True)
class Sent:
    """One frame the robot sent: when, to which client (None: broadcast), what."""

    t_ns: int
    client: int | None
    frame: bytes | str


class NetEndpoint:
    """The in-process network: host events in, robot frames out (``k.hw["net"]``)."""

    def __init__(self, k: Kernel) -> None:
        self.k = k
        self.outbox: list[Sent] = []
        self.inbox_log: list[tuple[int, str, int, Any]] = []
        self.clients: set[int] = set()
        self.listeners: list[Callable[[Sent], None]] = []
        self.dropped = 0
        self.auto_connect: list[int] = []  # host clients that connect as soon as the server runs
        self._handler: Callable[[str, int, Any], None] | None = None
        self._queue: Any = None
        self._boot = -1
        #: model the ESP-IDF Wi-Fi and lwIP tasks' work for each packet (emu/esp_system_tasks)
        self.system_tasks = True

    # ---------------------------------------------------------------- host side

    def connect(self, client: int = 1, at_ms: float | None = None) -> None:
        self._post("connect", client, None, at_ms)

    def disconnect(self, client: int = 1, at_ms: float | None = None) -> None:
        self._post("disconnect", client, None, at_ms)

    def inject(self, frame: bytes | str, client: int = 1, at_ms: float | None = None) -> None:
        """A WebSocket frame (binary ``bytes`` or text ``str``) from ``client`` arrives."""
        if not isinstance(frame, (bytes, bytearray, str)):
            raise TypeError(f"a frame is bytes or str, not {type(frame).__name__}")
        self._post("data", client, bytes(frame) if not isinstance(frame, str) else frame, at_ms)

    def sent_frames(self, client: int | None = None) -> list[Sent]:
        """Frames sent to ``client`` (including broadcasts)."""
        return [s for s in self.outbox if client is None or s.client in (None, client)]

    def _post(self, kind: str, client: int, data: Any, at_ms: float | None) -> None:
        at = self.k.now_ns if at_ms is None else int(round(at_ms * 1e6))
        self.k.call_at(at, self._arrive, kind, client, data, waker=True)

    def _arrive(self, kind: str, client: int, data: Any) -> None:
        self.inbox_log.append((self.k.now_ns, kind, client, data))
        if self._boot != self.k.boot_count:
            self._queue = None  # the chip restarted: its server is gone until started again
        if kind == "connect":
            self.clients.add(client)
        elif kind == "disconnect":
            self.clients.discard(client)
        if self._queue is None:
            self.dropped += 1  # no server yet: the TCP stack refuses the connection
            return
        nbytes = _size(data)
        st = self._systasks()
        if st is None:
            self._deliver(kind, client, data)
        else:  # Wi-Fi and lwIP first; lwIP's receive callback (in tcpip) posts the event
            queue = self._queue

            def deliver() -> None:
                if self._queue is queue:
                    self._deliver(kind, client, data)
            if kind in ("connect", "disconnect"):
                st.connection(kind == "connect", deliver)
            else:  # a WebSocket frame (or another request on the connection)
                st.receive(ws_segments(nbytes, masked=True), deliver)
        self.k.event("net_rx", what=kind, client=client, nbytes=nbytes)

    def _deliver(self, kind: str, client: int, data: Any) -> None:
        """AsyncTCP's event post to its queue: from lwIP's callback in ``tcpip``, which waits
        while the queue is full (``_send_async_event``, portMAX_DELAY); without the system
        tasks, at once from the arrival, dropped when full."""
        from emu.freertos import portMAX_DELAY, xQueueSend, xQueueSendFromISR
        item = (kind, client, data)
        if self.k.current_task is None:
            ok = xQueueSendFromISR(self._queue, item)
        else:
            ok = xQueueSend(self._queue, item, portMAX_DELAY)
        if not ok:
            self.dropped += 1  # the AsyncTCP event queue (64) is full: lwIP drops it

    def _systasks(self) -> EspSystemTasks | None:
        """This boot's started system tasks, if this endpoint models them."""
        if not self.system_tasks:
            return None
        st = self.k.sys.get(_SYSTASKS)
        return st if st is not None and st.started else None

    # ---------------------------------------------------------------- robot side

    def send(self, frame: bytes | str, client: int | None = None) -> bool:
        """The robot sends ``frame`` to ``client`` or to every connected client."""
        if client is not None and client not in self.clients:
            return False
        s = Sent(self.k.now_ns, client, frame if isinstance(frame, str) else bytes(frame))
        self.outbox.append(s)
        for fn in self.listeners:
            fn(s)
        st = self._systasks()
        if st is not None:
            n = _size(frame)
            streams = 1 if client is not None else len(self.clients)
            st.transmit(ws_segments(n, masked=False) * streams)
        self.k.event("net_tx", client=client, nbytes=len(frame))
        return True

    def client_count(self) -> int:
        return len(self.clients)

    def start_server(self, handler: Callable[[str, int, Any], None]) -> None:
        """Start ``async_tcp`` (once); ``handler(kind, client, data)`` runs in it."""
        from emu.freertos import xQueueCreate, xTaskCreatePinnedToCore
        self._handler = handler
        if self._queue is not None and self._boot == self.k.boot_count:
            return
        self._boot = self.k.boot_count
        if self.system_tasks:
            st = EspSystemTasks.get(self.k)
            if not st.started:
                st.wifi_start(ap=True)  # WiFiService has brought the AP up by now
        self._queue = xQueueCreate(ASYNC_TCP_QUEUE, 0)
        self._queue.name = "AsyncTCP _async_queue"  # the library's event queue (AsyncTCP.cpp)
        xTaskCreatePinnedToCore(self._async_tcp, "async_tcp", ASYNC_TCP_STACK, None,
                                ASYNC_TCP_PRIORITY, None, ASYNC_TCP_CORE)
        for client in self.auto_connect:
            self.connect(client)

    def _async_tcp(self, _arg: Any) -> None:
        from emu.freertos import portMAX_DELAY, xQueueReceive
        buf: list = [None]
        k = self.k
        while True:
            xQueueReceive(self._queue, buf, portMAX_DELAY)
            kind, client, data = buf[0]
            wdt = k.hw.get("watchdogs")  # CONFIG_ASYNC_TCP_USE_WDT: watched while it handles
            if wdt is not None:          # an event (AsyncTCP.cpp:300-310)
                wdt.add(k.current_task)
            if self._handler is not None:
                self._handler(kind, client, data)
            if wdt is not None:
                wdt.delete(k.current_task)


def _size(data: Any) -> int:
    """Bytes of a host event's payload (0 when it has no length)."""
    if data is None:
        return 0
    if isinstance(data, str):
        return len(data.encode("utf-8", "surrogateescape"))
    try:
        return len(data)
    except TypeError:
        return 0


def robot_net() -> NetEndpoint:
    """The running robot's network endpoint (created on first use)."""
    return board_device("net", NetEndpoint)
