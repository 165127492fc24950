"""WebWS: the robot side of the port-80 WebSocket `/ws` (WebWS.h/.cpp) over the in-process network.

Incoming events run in the `async_tcp` task (core 1, priority 10) that `begin()` starts through
``emu.net.robot_net().start_server``: connect/disconnect keep the client counter and call the
chime callbacks on 0 -> 1 and 1 -> 0; binary frames are decoded with ws_codec (only 11-byte
0x4242 control and 18-byte 0x5658/0x7678 vectors act, the seed's 0x5643 too); a text frame with
a motion-vector key goes to the same vector callback as a binary vector, any other text frame
is dispatched as a decoded TextCommand. Binary sends take ``sendMtx_`` with a 20 ms timeout and drop
the packet on a timeout; text sends take no lock; every send returns at once with no client.
The callbacks (std::function) and the counters are plain shared data in the firmware (H15, H8):
all instrumented.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from emu.arduino import millis
from emu.freertos import (
    pdMS_TO_TICKS,
    pdTRUE,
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

SEND_LOCK_MS = 20
CLEANUP_MS = 5000
WS_PATH = "/ws"
WEB_PORT = 80
AP_CLIENT_NET = "192.168.4."  # emulation: soft-AP clients get 192.168.4.(1 + client id)


def client_ip(client: int) -> str:
    """The remote address the emulated network gives a client."""
    return f"{AP_CLIENT_NET}{1 + int(client) % 254}"

ControlCb = Callable[[int, float], None]
VectorCb = Callable[[float, float, float], None]
TextCb = Callable[[TextCommand], None]
VoidCb = Callable[[], None]


@dataclass
class WebWSStats:
    """Test-side counters (not firmware state)."""

    rx_control: int = 0
    rx_vector: int = 0
    rx_text: int = 0
    rx_rejected: int = 0
    sent_binary: int = 0
    sent_text: int = 0
    dropped_binary: int = 0
    cleanups: int = 0


class WebWS:
    """AsyncWebServer port 80 + AsyncWebSocket /ws and the send helpers."""

    clients_ = shared_field(0, name="WebWS.clients_")
    last_disconnect_ms_ = shared_field(0, name="WebWS.lastDisconnectMs_")
    on_control_ = shared_field(None, name="WebWS.onControl_")
    on_motion_vec_ = shared_field(None, name="WebWS.onMotionVec_")
    on_text_ = shared_field(None, name="WebWS.onText_")
    on_connect_ = shared_field(None, name="WebWS.onConnect_")
    on_disconnect_ = shared_field(None, name="WebWS.onDisconnect_")

    def __init__(self, pad_ambiguous: bool = False) -> None:
        self.pad_ambiguous = pad_ambiguous  # fix h24: pad every 20/44/76-byte frame but the pose
        self.send_mtx_: Any = None
        self.started = False
        self.last_cleanup_ms_: Shared[int] = Shared("WebWS.poll.lastCleanupMs", 0)  # static
        self.stats = WebWSStats()

    # ---- callbacks ------------------------------------------------------------------------
    def on_control(self, fn: ControlCb | None) -> None:
        """Binary 0x4242 control: fn(dir, speed)."""
        self.on_control_ = fn

    def on_motion_vec(self, fn: VectorCb | None) -> None:
        """Binary vector: fn(longitudinal, lateral, rotational)."""
        self.on_motion_vec_ = fn

    def on_text(self, fn: TextCb | None) -> None:
        """Text message, decoded: fn(command)."""
        self.on_text_ = fn

    def on_connect(self, fn: VoidCb | None) -> None:
        """First client connected (0 -> 1)."""
        self.on_connect_ = fn

    def on_disconnect(self, fn: VoidCb | None) -> None:
        """Last client gone (1 -> 0)."""
        self.on_disconnect_ = fn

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
            cost("ws.event")
            self._cleanup()
            n = self.clients_ + 1
            self.clients_ = n
            serial_printf("[WS] CONNECT id=%lu ip=%s t=%lu clients=%u\n", client,
                          client_ip(client), millis(), n)
            cb = self.on_connect_
            if n == 1 and cb is not None:
                cb()
        elif kind == "disconnect":
            cost("ws.event")
            n = self.clients_
            was = n
            if n > 0:
                n -= 1
                self.clients_ = n
            serial_printf("[WS] DISCONNECT id=%lu t=%lu clients=%u\n", client, millis(), n)
            if was > 0 and n == 0:
                self.last_disconnect_ms_ = millis()
                cb = self.on_disconnect_
                if cb is not None:
                    cb()
        elif kind == "data":
            self._on_data(data)

    def _on_data(self, data: Any) -> None:
        text = isinstance(data, str)
        cost("ws.rx_text" if text else "ws.rx_binary")
        msg = decode_incoming(data)
        st = self.stats
        if isinstance(msg, Rejected):
            st.rx_rejected += 1
        elif isinstance(msg, ControlFrame):
            st.rx_control += 1
            cb = self.on_control_
            if cb is not None:
                cb(msg.dir, msg.speed)
        elif isinstance(msg, VectorFrame | TextVector):
            st.rx_vector += 1  # a text vector goes through the same callback (WebWS.cpp)
            cb = self.on_motion_vec_
            if cb is not None:
                cb(msg.longitudinal, msg.lateral, msg.rotational)
        else:
            st.rx_text += 1
            cb = self.on_text_
            if cb is not None:
                cb(msg)

    # ---- housekeeping ---------------------------------------------------------------------
    def poll(self) -> None:
        """Client cleanup at most every 5 s (one function-local static timer for all callers)."""
        now = millis()
        if now - self.last_cleanup_ms_.get() >= CLEANUP_MS:
            self.last_cleanup_ms_.set(now)
            self._cleanup()

    def _cleanup(self) -> None:
        """cleanupClients: the in-process network has no dead clients to prune."""
        self.stats.cleanups += 1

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

    def _send_binary(self, frame: bytes) -> bool:
        net = robot_net()
        if not self.started or net.client_count() == 0:
            return False
        if xSemaphoreTake(self.send_mtx_, pdMS_TO_TICKS(SEND_LOCK_MS)) != pdTRUE:
            self.stats.dropped_binary += 1
            return False
        cost("ws.send_binary")
        net.send(frame)
        xSemaphoreGive(self.send_mtx_)
        self.stats.sent_binary += 1
        return True

    def send_text(self, text: str) -> bool:
        """textAll, no lock; nothing with no client."""
        net = robot_net()
        if not self.started or net.client_count() == 0:
            return False
        cost("ws.send_text")
        net.send(text)
        self.stats.sent_text += 1
        return True

    def send_pose(self, seq: int, t_ms: int, x_mm: float, y_mm: float, yaw_rad: float) -> bool:
        """The 20-byte pose (yaw in degrees, rad2deg of the PoseBus yaw)."""
        return self._send_binary(encode_pose(seq, t_ms, x_mm, y_mm, yaw_rad))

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
