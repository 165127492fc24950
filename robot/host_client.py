"""A Python asyncio host client for a served robot: the UIs' commands out, every packet decoded.

::

    async with RobotClient("ws://127.0.0.1:8080/ws") as bot:
        await bot.drive(0.5, 0.0, 0.0)               # {"log":0.5,"lat":0,"rot":0}, as firmware/data
        pose = await bot.next_packet(PosePacket)      # the 20-byte pose, decoded
        await bot.vector(0.0, 0.0, 0.0)               # the binary 0x5658 vector frame
        await bot.control(DriveDir.STOP, 0.0)         # the 11-byte 0x4242 control frame

Every robot message is decoded with the firmware port's own decoders (``services.net``): pose,
AprilTags, legacy LiDAR, Scan3D, snapshot, full and delta map, battery and calibration text; a
message no decoder accepts arrives as ``Rejected``. Received packets are kept in a bounded
buffer (``packets``) and can be awaited by kind with :meth:`RobotClient.next_packet`.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections import deque
from dataclasses import dataclass
from typing import Any, TypeVar

import aiohttp

from services.core.drive_defs import DriveDir
from services.net.ws_codec import (
    AprilTagsPacket,
    BatteryText,
    CalibStatus,
    LidarPacket,
    MapDeltaPacket,
    MapFullPacket,
    PosePacket,
    Rejected,
    Scan3DPacket,
    SnapshotPacket,
    decode_outgoing,
    encode_control,
    encode_vector,
)
from services.net.ws_text import (
    text_buzzer,
    text_calibrate,
    text_camera,
    text_led,
    text_motion_flags,
    text_servo,
    text_vector,
)

P = TypeVar("P")
KEEP = 4096

#: every kind a robot message decodes to
PACKET_KINDS = (PosePacket, AprilTagsPacket, LidarPacket, Scan3DPacket, SnapshotPacket,
                MapFullPacket, MapDeltaPacket, BatteryText, CalibStatus, Rejected)


@dataclass(frozen=True)
class Received:
    """One robot message: when it arrived (loop time, s), its raw frame and its decoding."""

    t_s: float
    raw: bytes | str
    packet: Any


class RobotClient:
    """One WebSocket client of a served robot (``ws://HOST:PORT/ws``)."""

    def __init__(self, url: str, keep: int = KEEP) -> None:
        self.url = url
        self.packets: deque[Received] = deque(maxlen=keep)
        self.counts: dict[str, int] = {}
        self._session: aiohttp.ClientSession | None = None
        self._ws: aiohttp.ClientWebSocketResponse | None = None
        self._reader: asyncio.Task | None = None
        self._seq = 0
        self._new = asyncio.Condition()
        self.closed = asyncio.Event()

    async def __aenter__(self) -> RobotClient:
        await self.connect()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    async def connect(self, timeout_s: float = 10.0) -> None:
        """Open the WebSocket and start reading."""
        self._session = aiohttp.ClientSession()
        try:
            self._ws = await asyncio.wait_for(self._session.ws_connect(self.url, autoping=True),
                                              timeout_s)
        except BaseException:
            await self._session.close()
            raise
        self._reader = asyncio.ensure_future(self._read())

    async def close(self) -> None:
        """Close the socket (the robot sees a disconnect)."""
        if self._ws is not None:
            await self._ws.close()
        if self._reader is not None:
            self._reader.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await self._reader
        if self._session is not None:
            await self._session.close()
        self.closed.set()

    async def _read(self) -> None:
        assert self._ws is not None
        loop = asyncio.get_running_loop()
        try:
            async for msg in self._ws:
                if msg.type == aiohttp.WSMsgType.TEXT:
                    raw: bytes | str = msg.data
                elif msg.type == aiohttp.WSMsgType.BINARY:
                    raw = bytes(msg.data)
                else:
                    continue
                pkt = decode_outgoing(raw)
                name = type(pkt).__name__
                self.counts[name] = self.counts.get(name, 0) + 1
                self.packets.append(Received(loop.time(), raw, pkt))
                async with self._new:
                    self._new.notify_all()
        finally:
            self.closed.set()
            async with self._new:
                self._new.notify_all()

    def of_kind(self, kind: type[P]) -> list[P]:
        """The buffered packets of one kind, oldest first."""
        return [r.packet for r in self.packets if isinstance(r.packet, kind)]

    async def next_packet(self, kind: type[P], timeout_s: float = 10.0) -> P:
        """Wait for the next packet of ``kind`` received from now on."""
        start = self.counts.get(kind.__name__, 0)

        def arrived() -> bool:
            return self.counts.get(kind.__name__, 0) > start or self.closed.is_set()
        async with self._new:
            await asyncio.wait_for(self._new.wait_for(arrived), timeout_s)
        if self.counts.get(kind.__name__, 0) <= start:
            raise ConnectionError(f"the robot closed the connection before a {kind.__name__}")
        return self.of_kind(kind)[-1]

    # ---- sending -----------------------------------------------------------------------
    async def send_text(self, text: str) -> None:
        """Any text frame."""
        assert self._ws is not None, "not connected"
        await self._ws.send_str(text)

    async def send_binary(self, frame: bytes) -> None:
        """Any binary frame."""
        assert self._ws is not None, "not connected"
        await self._ws.send_bytes(frame)

    def _next_seq(self) -> int:
        self._seq = (self._seq + 1) & 0xFFFFFFFF
        return self._seq

    async def drive(self, log: float, lat: float, rot: float) -> None:
        """The on-board UI's text vector (forward +, right +, counter-clockwise +)."""
        await self.send_text(text_vector(log, lat, rot))

    async def vector(self, longitudinal: float, lateral: float, rotational: float) -> None:
        """The 18-byte binary vector frame (magic 0x5658)."""
        await self.send_binary(encode_vector(self._next_seq(), longitudinal, lateral,
                                             rotational))

    async def control(self, direction: DriveDir | int, speed: float) -> None:
        """The 11-byte 0x4242 control frame (software/web-ui's)."""
        await self.send_binary(encode_control(self._next_seq(), int(direction), speed))

    async def stop(self) -> None:
        """A zero text vector (the robot has no deadman on this path: send a stop)."""
        await self.drive(0.0, 0.0, 0.0)

    async def camera(self, on: bool, cv: str | None = None) -> None:
        """{"camera":"on"|"off"} with an optional CV consumer."""
        await self.send_text(text_camera(on, cv))

    async def calibrate(self, cancel: bool = False) -> None:
        """{"cmd":"calibrate"} or its cancel."""
        await self.send_text(text_calibrate(cancel))

    async def motion_flags(self, field_centric: bool, heading_hold: bool) -> None:
        """The FC button's field_centric/heading_hold_enabled message."""
        await self.send_text(text_motion_flags(field_centric, heading_hold))

    async def servo(self, index: int, deg: float) -> None:
        """{"servo1":deg} / {"servo2":deg}."""
        await self.send_text(text_servo(index, deg))

    async def buzzer(self, hz: int) -> None:
        """{"buzzer":hz} (0: off)."""
        await self.send_text(text_buzzer(hz))

    async def led(self, r: int, g: int, b: int) -> None:
        """{"led":{"r":..,"g":..,"b":..}}."""
        await self.send_text(text_led(r, g, b))


__all__ = ["PACKET_KINDS", "DriveDir", "Received", "RobotClient"]
