"""WebWS: the robot side of the port-80 WebSocket `/ws` (WebWS.h/.cpp) over the in-process network.

Incoming events run in the `async_tcp` task (core 1, priority 10) that `begin()` starts through
``emu.net.robot_net().start_server``. AsyncWebSocket's side is ported too: its client list (ids
from 1 in every boot, +1 per connection; statuses), ``count()`` (connected clients only) and
``cleanupClients()``, which the connect handler and the 5 s poll call: with more than 8
connected clients the oldest in the list is closed, then gone clients are erased. Connect and
disconnect keep the app's client counter and call the chime callbacks on 0 -> 1 and 1 -> 0.
A data event is acted on only for the first piece of a final frame (WebWS.cpp: ``!final ||
index != 0`` and empty pieces are skipped; a continuation's opcode is neither text nor binary),
with the piece's own length: a live host posts a frame split across TCP segments as pieces
(``WsPiece``), the in-process network whole frames. Binary frames are decoded with ws_codec
(only 11-byte 0x4242 control and 18-byte 0x5658/0x7678 vectors act, the seed's 0x5643 too); a
text frame with a motion-vector key goes to the same vector callback as a binary vector, any
other text frame is dispatched as a decoded TextCommand. Binary sends take ``sendMtx_`` with a
20 ms timeout and drop the packet on a timeout (H22b: ``cam`` preempted on core 0 while it
holds the mutex makes net_tx drop a pose; ``send_pose_status`` tells that timeout apart for fix
h22's retry); text sends take no lock; every send returns at once with no client. The
callbacks (std::function) and the client list are plain shared data in the firmware (H15, H8),
instrumented; the counter and last-disconnect time are volatile words (relaxed atomics).
Fixes h8 and h15 lock the list and the callbacks.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

from emu.arduino import millis
from emu.freertos import (
    pdMS_TO_TICKS,
    pdTRUE,
    portMAX_DELAY,
    vQueueAddToRegistry,
    vTaskDelay,
    xSemaphoreCreateMutex,
    xSemaphoreGive,
    xSemaphoreTake,
)
from emu.net import robot_net
from emu.shared import Shared, shared_field
from services.costs import cost
from services.net.ws_codec import (
    ControlFrame,
    Rejected,
    TextCommand,
    TextVector,
    VectorFrame,
    decode_incoming,
    encode_pose,
)
from services.net.ws_packets import (
    MapDeltaPacket,
    MapFullPacket,
    MapHeader,
    SnapshotPacket,
    pad_if_ambiguous,
)
from services.util.c_printf import serial_printf
from services.util.volatile import volatile_field

SEND_LOCK_MS = 20
CLEANUP_MS = 5000
WS_PATH = "/ws"
WEB_PORT = 80
AP_CLIENT_NET = "192.168.4."  # emulation: soft-AP clients get 192.168.4.(1 + host key)
DEFAULT_MAX_WS_CLIENTS = 8  # ESPAsyncWebServer on the ESP32: cleanupClients()'s default cap
# AsyncWebSocketClient statuses and the frame opcodes AwsFrameInfo carries
WS_DISCONNECTED, WS_CONNECTED, WS_DISCONNECTING = 0, 1, 2
WS_CONTINUATION, WS_TEXT, WS_BINARY = 0, 1, 2
SEND_OK, SEND_NO_CLIENT, SEND_TIMEOUT = 0, 1, 2  # how a binary send ended (fix h22 asks)


def client_ip(client: int) -> str:
    """The remote address the emulated network gives the connection with host key ``client``."""
    return f"{AP_CLIENT_NET}{1 + int(client) % 254}"

ControlCb = Callable[[int, float], None]
VectorCb = Callable[[float, float, float], None]
TextCb = Callable[[TextCommand], None]
VoidCb = Callable[[], None]


def _close_client(net: Any, host: int) -> None:
    """AsyncWebSocketClient::close(): the network stops sending to ``host`` and closes it. A
    live network closes the socket (its end comes back as the disconnect); the in-process host
    answers the close at once, so its disconnect follows now."""
    close = getattr(net, "close_client", None)
    if close is not None:
        close(host)
    elif host in net.clients:
        net.clients.discard(host)
        net.disconnect(host)


@dataclass(frozen=True)
class AwsFrameInfo:
    """What AsyncWebSocket hands WS_EVT_DATA with each piece of a frame it received.

    ``final``: the frame's FIN bit; ``opcode``: the frame's opcode (0 for a continuation);
    ``index``: the piece's offset in the frame's payload; ``len``: the frame's payload length.
    A frame split across TCP segments arrives as several pieces with the same FIN and opcode.
    """

    final: bool
    opcode: int
    index: int
    len: int


@dataclass(frozen=True)
class WsPiece:
    """One WS_EVT_DATA: a frame's info and the bytes of this piece."""

    info: AwsFrameInfo
    data: bytes

    def __len__(self) -> int:
        return len(self.data)

    @staticmethod
    def from_host(d: dict[str, Any]) -> WsPiece:
        """The piece a live host posts as a dict (final, opcode, index, len, body)."""
        try:
            info = AwsFrameInfo(bool(d["final"]), int(d["opcode"]), int(d["index"]), int(d["len"]))
            body = d["body"]
        except KeyError as e:
            raise ValueError(f"a WebSocket piece needs final, opcode, index, len and body; "
                             f"missing {e}") from None
        if not isinstance(body, bytes | bytearray):
            raise ValueError(f"a WebSocket piece's body is bytes, not {type(body).__name__}")
        return WsPiece(info, bytes(body))


@dataclass(frozen=True)
class AsyncWebSocketClient:
    """One entry of AsyncWebSocket's client list: the library's id, the connection, its status."""

    id: int
    host: int
    status: int = WS_CONNECTED


@dataclass
class WebWSStats:
    """Test-side counters (not firmware state)."""

    rx_control: int = 0
    rx_vector: int = 0
    rx_text: int = 0
    rx_rejected: int = 0
    rx_ignored: int = 0  # pieces the handler skips: FIN clear, not the first piece, empty
    sent_binary: int = 0
    sent_text: int = 0
    dropped_binary: int = 0
    cleanups: int = 0
    closed_oldest: int = 0


class WebWS:
    """AsyncWebServer port 80 + AsyncWebSocket /ws and the send helpers.

    ``lock_clients`` (fix h8) takes a client-list mutex around every use of AsyncWebSocket's
    client list (connect, cleanup and its 5 s timer, count, textAll, binaryAll);
    ``lock_callbacks`` (fix h15) assigns and reads the five callbacks under a mutex.
    """

    clients_ = volatile_field(0, name="WebWS.clients_")  # volatile uint32 (WebWS.h:121-122)
    last_disconnect_ms_ = volatile_field(0, name="WebWS.lastDisconnectMs_")
    on_control_ = shared_field(None, name="WebWS.onControl_")
    on_motion_vec_ = shared_field(None, name="WebWS.onMotionVec_")
    on_text_ = shared_field(None, name="WebWS.onText_")
    on_connect_ = shared_field(None, name="WebWS.onConnect_")
    on_disconnect_ = shared_field(None, name="WebWS.onDisconnect_")

    def __init__(self, pad_ambiguous: bool = False, lock_clients: bool = False,
                 lock_callbacks: bool = False) -> None:
        self.pad_ambiguous = pad_ambiguous  # fix h24: pad every 20/44/76-byte frame but the pose
        self.send_mtx_: Any = None
        self.started = False
        self.last_cleanup_ms_: Shared[int] = Shared("WebWS.poll.lastCleanupMs", 0)  # static
        # AsyncWebSocket's client list (no lock in the library, H8): a tuple replaced on change
        self.ws_clients_: Shared[tuple[AsyncWebSocketClient, ...]] = Shared(
            "WebWS.ws_._clients", ())
        self.next_id_ = 1  # AsyncWebSocket::_cNextId: the object is built anew at every boot
        self.list_mtx_: Any = xSemaphoreCreateMutex() if lock_clients else None
        self.cb_mtx_: Any = xSemaphoreCreateMutex() if lock_callbacks else None
        self.stats = WebWSStats()

    # ---- callbacks ------------------------------------------------------------------------
    def _set_cb(self, attr: str, fn: Any) -> None:
        if self.cb_mtx_ is not None:
            xSemaphoreTake(self.cb_mtx_, portMAX_DELAY)
        setattr(self, attr, fn)
        if self.cb_mtx_ is not None:
            xSemaphoreGive(self.cb_mtx_)

    def _cb(self, attr: str) -> Any:
        """The callback async_tcp is about to call (a copy taken under the lock with h15)."""
        if self.cb_mtx_ is None:
            return getattr(self, attr)
        xSemaphoreTake(self.cb_mtx_, portMAX_DELAY)
        fn = getattr(self, attr)
        xSemaphoreGive(self.cb_mtx_)
        return fn

    def on_control(self, fn: ControlCb | None) -> None:
        """Binary 0x4242 control: fn(dir, speed)."""
        self._set_cb("on_control_", fn)

    def on_motion_vec(self, fn: VectorCb | None) -> None:
        """Binary vector: fn(longitudinal, lateral, rotational)."""
        self._set_cb("on_motion_vec_", fn)

    def on_text(self, fn: TextCb | None) -> None:
        """Text message, decoded: fn(command)."""
        self._set_cb("on_text_", fn)

    def on_connect(self, fn: VoidCb | None) -> None:
        """First client connected (0 -> 1)."""
        self._set_cb("on_connect_", fn)

    def on_disconnect(self, fn: VoidCb | None) -> None:
        """Last client gone (1 -> 0)."""
        self._set_cb("on_disconnect_", fn)

    # ---- the client list (AsyncWebSocket) -------------------------------------------------
    def _lock_list(self) -> None:
        if self.list_mtx_ is not None:
            xSemaphoreTake(self.list_mtx_, portMAX_DELAY)

    def _unlock_list(self) -> None:
        if self.list_mtx_ is not None:
            xSemaphoreGive(self.list_mtx_)

    def _count(self) -> int:
        """AsyncWebSocket::count(): the clients whose status is WS_CONNECTED."""
        return sum(1 for c in self.ws_clients_.get() if c.status == WS_CONNECTED)

    def _set_status(self, host: int, status: int) -> AsyncWebSocketClient | None:
        lst = self.ws_clients_.get()
        for i, c in enumerate(lst):
            if c.host == host and c.status != WS_DISCONNECTED:
                self.ws_clients_.set(lst[:i] + (replace(c, status=status),) + lst[i + 1:])
                return c
        return None

    def _cleanup(self) -> None:
        """cleanupClients(8): with more than 8 connected, close the oldest (the list's front,
        whatever its status); then erase the clients whose connection is gone."""
        self.stats.cleanups += 1
        lst = self.ws_clients_.get()
        if sum(1 for c in lst if c.status == WS_CONNECTED) > DEFAULT_MAX_WS_CLIENTS:
            front = lst[0]
            if front.status == WS_CONNECTED:  # AsyncWebSocketClient::close() acts once
                self._set_status(front.host, WS_DISCONNECTING)
                self.stats.closed_oldest += 1
                _close_client(robot_net(), front.host)
            lst = self.ws_clients_.get()
        kept = tuple(c for c in lst if c.status != WS_DISCONNECTED)
        if len(kept) != len(lst):
            self.ws_clients_.set(kept)

    def client_ids(self) -> list[int]:
        """The library ids of the clients in the list (test side)."""
        return [c.id for c in self.ws_clients_.peek()]

    # ---- server ---------------------------------------------------------------------------
    def begin(self) -> bool:
        """Create the send mutex and start the server (this starts async_tcp)."""
        if self.send_mtx_ is None:
            self.send_mtx_ = xSemaphoreCreateMutex()
            vQueueAddToRegistry(self.send_mtx_, "WebWS.sendMtx_")
        robot_net().start_server(self._on_event)
        self.started = True
        return True

    def stop(self) -> None:
        """Close all clients, 100 ms, end, 100 ms (only on the dead Wi-Fi stop path)."""
        vTaskDelay(pdMS_TO_TICKS(100))
        self.started = False
        vTaskDelay(pdMS_TO_TICKS(100))

    def _on_event(self, kind: str, client: int, data: Any) -> None:
        """async_tcp: one connect, disconnect or data event (WebWS.cpp:57-152)."""
        if kind == "connect":
            self._lock_list()
            cid = self.next_id_  # the library adds the client, then raises WS_EVT_CONNECT
            self.next_id_ = cid + 1
            self.ws_clients_.set(self.ws_clients_.get() + (AsyncWebSocketClient(cid, client),))
            cost("ws.event")
            self._cleanup()
            self._unlock_list()
            n = self.clients_ + 1
            self.clients_ = n
            serial_printf("[WS] CONNECT id=%lu ip=%s t=%lu clients=%u\n", cid,
                          client_ip(client), millis(), n)
            cb = self._cb("on_connect_")
            if n == 1 and cb is not None:
                cb()
        elif kind == "disconnect":
            self._lock_list()
            c = self._set_status(client, WS_DISCONNECTED)
            self._unlock_list()
            cost("ws.event")
            n = self.clients_
            was = n
            if n > 0:
                n -= 1
                self.clients_ = n
            serial_printf("[WS] DISCONNECT id=%lu t=%lu clients=%u\n",
                          c.id if c is not None else 0, millis(), n)
            if was > 0 and n == 0:
                self.last_disconnect_ms_ = millis()
                cb = self._cb("on_disconnect_")
                if cb is not None:
                    cb()
        elif kind == "data":
            self._on_data(data)

    def _on_data(self, data: Any) -> None:
        """WS_EVT_DATA: only the first piece of a final frame, and not an empty one
        (``if (!info->final || info->index != 0) break``; ``len == 0``: break)."""
        st = self.stats
        if isinstance(data, WsPiece):
            info = data.info
            if not data.data or not info.final or info.index != 0 \
                    or info.opcode not in (WS_TEXT, WS_BINARY):
                st.rx_ignored += 1
                return
            text = info.opcode == WS_TEXT
            cost("ws.rx_text" if text else "ws.rx_binary")
            msg = decode_incoming(data.data, text=text)
        else:
            if len(data) == 0:
                st.rx_ignored += 1
                return
            text = isinstance(data, str)
            cost("ws.rx_text" if text else "ws.rx_binary")
            msg = decode_incoming(data)
        if isinstance(msg, Rejected):
            st.rx_rejected += 1
        elif isinstance(msg, ControlFrame):
            st.rx_control += 1
            cb = self._cb("on_control_")
            if cb is not None:
                cb(msg.dir, msg.speed)
        elif isinstance(msg, VectorFrame | TextVector):
            st.rx_vector += 1  # a text vector goes through the same callback (WebWS.cpp)
            cb = self._cb("on_motion_vec_")
            if cb is not None:
                cb(msg.longitudinal, msg.lateral, msg.rotational)
        else:
            st.rx_text += 1
            cb = self._cb("on_text_")
            if cb is not None:
                cb(msg)

    # ---- housekeeping ---------------------------------------------------------------------
    def poll(self) -> None:
        """Client cleanup at most every 5 s (one function-local static timer for all callers)."""
        self._lock_list()
        now = millis()
        if now - self.last_cleanup_ms_.get() >= CLEANUP_MS:
            self._cleanup()
            self.last_cleanup_ms_.set(now)
        self._unlock_list()

    def client_count(self) -> int:
        """The app's client counter."""
        return int(self.clients_)

    def last_disconnect_ms(self) -> int:
        """millis() when the last client left (0: never)."""
        return int(self.last_disconnect_ms_)

    # ---- sends ----------------------------------------------------------------------------
    def send_binary(self, frame: bytes) -> bool:
        """binaryAll under sendMtx_ (20 ms); dropped on a timeout or with no client. With fix
        h24 a frame of 20, 44 or 76 bytes gets one padding byte (the pose is sent unpadded)."""
        if self.pad_ambiguous:
            frame = pad_if_ambiguous(frame)
        return self._send_binary(frame)

    def _has_clients(self) -> bool:
        """``if (ws_.count() == 0) return;`` at the top of every send helper."""
        if not self.started:
            return False
        self._lock_list()
        n = self._count()
        self._unlock_list()
        return n > 0

    def _all(self, frame: bytes | str) -> None:
        """textAll/binaryAll: queue the frame to every connected client of the list."""
        self._lock_list()
        if self._count() > 0:
            robot_net().send(frame)
        self._unlock_list()

    def _send_binary(self, frame: bytes) -> bool:
        return self._send_binary_status(frame) == SEND_OK

    def _send_binary_status(self, frame: bytes) -> int:
        """sendBinary's steps: SEND_NO_CLIENT, SEND_TIMEOUT (dropped: sendMtx_ not had in
        20 ms, WebWS.cpp:165-168) or SEND_OK."""
        if not self._has_clients():
            return SEND_NO_CLIENT
        if xSemaphoreTake(self.send_mtx_, pdMS_TO_TICKS(SEND_LOCK_MS)) != pdTRUE:
            self.stats.dropped_binary += 1
            return SEND_TIMEOUT
        cost("ws.send_binary")
        self._all(frame)
        xSemaphoreGive(self.send_mtx_)
        self.stats.sent_binary += 1
        return SEND_OK

    def send_text(self, text: str) -> bool:
        """textAll, no lock (but the client-list lock with fix h8); nothing with no client."""
        if not self._has_clients():
            return False
        cost("ws.send_text")
        self._all(text)
        self.stats.sent_text += 1
        return True

    def send_pose(self, seq: int, t_ms: int, x_mm: float, y_mm: float, yaw_rad: float) -> bool:
        """The 20-byte pose (yaw in degrees, rad2deg of the PoseBus yaw)."""
        return self._send_binary(encode_pose(seq, t_ms, x_mm, y_mm, yaw_rad))

    def send_pose_status(self, seq: int, t_ms: int, x_mm: float, y_mm: float,
                         yaw_rad: float) -> int:
        """send_pose telling a sendMtx_ timeout (SEND_TIMEOUT) from no client (fix h22)."""
        return self._send_binary_status(encode_pose(seq, t_ms, x_mm, y_mm, yaw_rad))

    def send_snapshot(self, seq: int, t_ms: int, tag_id: int, jpeg: bytes) -> bool:
        """sendSnapshot: nothing for an empty JPEG; a 20/44/76-byte one unpadded (H24)."""
        data = SnapshotPacket(seq, t_ms, tag_id, jpeg).pack()
        return data is not None and self.send_binary(data)

    def send_map_full(self, header: MapHeader, cells: bytes) -> bool:
        """sendOccupancyMapFull: 33 + nx*ny bytes (H24: a 1x11 map is 44)."""
        return self.send_binary(MapFullPacket(header, cells).pack())

    def send_map_delta(self, header: MapHeader, changes: tuple[tuple[int, int, int], ...]) -> bool:
        """sendOccupancyMapDelta: nothing without changes (H24: 3 changes make 44 bytes)."""
        data = MapDeltaPacket(header, changes).pack()
        return data is not None and self.send_binary(data)
