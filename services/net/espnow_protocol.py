"""EspNowProtocol.h: ESP-NOW frame layouts (protocol-ws.md section 6) as data, encode/decode.

Every frame: 11-byte header (magic 0xB6, version 1, type, 8-byte device_id); auth-bearing types
add 8-byte pairing_key + u32 session_token. Decoders return a `Rejected` for what the robot drops
(wrong magic/version/device, auth frames shorter than header + 12) and never raise. Session
logic (claim, lease, deadman) belongs to EspNowService, not here.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from enum import IntEnum

from services.config.app_config import consumer_hex_id
from services.config.c_numbers import f32
from services.core.drive_defs import clamp_unit, drive_vector
from services.net.rejection import Rejected, RejectReason

MAGIC = 0xB6
VERSION = 1
MAX_FRAME = 250
HEADER = struct.Struct("<BBB8s")
AUTH = struct.Struct("<8sI")
SCRIPT_CHUNK_BYTES = 220
SCRIPT_MAX_BYTES = 64 * 1024
FW_VERSION = 1


class MsgType(IntEnum):
    """Frame types (byte 2 of the header)."""

    BEACON = 0x01
    PROBE = 0x02
    PROBE_ACK = 0x03
    BLINK = 0x10
    CLAIM = 0x20
    CLAIM_ACK = 0x21
    COMMAND = 0x30
    RESPONSE = 0x31
    HEARTBEAT = 0x40
    RELEASE = 0x50
    SCRIPT_LOG = 0x60
    SCRIPT_DONE = 0x61
    SCRIPT_STARTED = 0x62
    AUTH_FAIL = 0xE0


AUTH_TYPES = frozenset({MsgType.BLINK, MsgType.CLAIM, MsgType.COMMAND, MsgType.HEARTBEAT,
                        MsgType.RELEASE})

PAYLOADS: dict[MsgType, tuple[struct.Struct, tuple[str, ...]]] = {
    MsgType.BEACON: (struct.Struct("<BBH"), ("status", "battery_pct", "fw")),
    MsgType.PROBE: (struct.Struct("<"), ()),
    MsgType.PROBE_ACK: (struct.Struct("<BB"), ("status", "battery_pct")),
    MsgType.BLINK: (struct.Struct("<"), ()),
    MsgType.CLAIM: (struct.Struct("<8s"), ("dongle_id",)),
    MsgType.CLAIM_ACK: (struct.Struct("<BI"), ("result", "session_token")),
    MsgType.COMMAND: (struct.Struct("<B"), ("sub",)),
    MsgType.RESPONSE: (struct.Struct("<H"), ("req_id",)),
    MsgType.HEARTBEAT: (struct.Struct("<"), ()),
    MsgType.RELEASE: (struct.Struct("<"), ()),
    MsgType.SCRIPT_LOG: (struct.Struct("<"), ()),  # then UTF-8 text, no NUL
    MsgType.SCRIPT_DONE: (struct.Struct("<B"), ("exit_code",)),
    MsgType.SCRIPT_STARTED: (struct.Struct("<"), ()),
    MsgType.AUTH_FAIL: (struct.Struct("<B"), ("reason",)),
}
"""Fixed part of each payload (after header and auth); anything after it is free data."""


class CommandSub(IntEnum):
    """COMMAND sub-types."""

    DRIVE = 0x01
    DRIVE_VEC = 0x02
    STOP = 0x03
    LED = 0x10
    SERVO = 0x11
    BUZZER = 0x12
    READ = 0x20
    PHOTO = 0x30
    SCRIPT_BEGIN = 0x40
    SCRIPT_CHUNK = 0x41
    SCRIPT_RUN = 0x42
    SCRIPT_STOP = 0x43


COMMAND_ARGS: dict[CommandSub, struct.Struct] = {
    CommandSub.DRIVE: struct.Struct("<Bf"),
    CommandSub.DRIVE_VEC: struct.Struct("<fff"),
    CommandSub.STOP: struct.Struct("<"),
    CommandSub.LED: struct.Struct("<BBB"),
    CommandSub.SERVO: struct.Struct("<Bf"),
    CommandSub.BUZZER: struct.Struct("<H"),
    CommandSub.READ: struct.Struct("<B"),
    CommandSub.PHOTO: struct.Struct("<"),  # reserved, ignored
    CommandSub.SCRIPT_BEGIN: struct.Struct("<IB"),
    CommandSub.SCRIPT_CHUNK: struct.Struct("<H"),  # then the chunk data
    CommandSub.SCRIPT_RUN: struct.Struct("<B"),
    CommandSub.SCRIPT_STOP: struct.Struct("<"),
}


class ReadSensor(IntEnum):
    """READ sensor ids and (below) their RESPONSE data layouts."""

    DISTANCE = 0x01  # f32 cm, -1 if none
    HEADING = 0x02  # f32 degrees CCW, +-180
    POSE = 0x03  # 3 x f32: x mm, y mm, heading deg
    BATTERY = 0x04  # u8 percent


READ_RESPONSES: dict[ReadSensor, struct.Struct] = {
    ReadSensor.DISTANCE: struct.Struct("<f"),
    ReadSensor.HEADING: struct.Struct("<f"),
    ReadSensor.POSE: struct.Struct("<fff"),
    ReadSensor.BATTERY: struct.Struct("<B"),
}


class AuthFailReason(IntEnum):
    """AUTH_FAIL reason byte."""

    BAD_KEY = 0
    DENIED = 1
    NO_CLAIM = 2


@dataclass(frozen=True)
class EspNowFrame:
    """A decoded frame: type, device id, auth block (auth types only) and the payload bytes."""

    type: int
    device_id: bytes
    payload: bytes = b""
    pairing_key: bytes | None = None
    session_token: int | None = None

    def pack(self) -> bytes:
        """Wire bytes (header, auth block for auth types, payload); at most 250 bytes."""
        data = HEADER.pack(MAGIC, VERSION, self.type & 0xFF, bytes(self.device_id).ljust(8, b"\0"))
        if self.type in AUTH_TYPES:
            key = bytes(self.pairing_key or bytes(8)).ljust(8, b"\0")
            data += AUTH.pack(key, (self.session_token or 0) & 0xFFFFFFFF)
        data += bytes(self.payload)
        if len(data) > MAX_FRAME:
            raise ValueError(f"ESP-NOW frame of {len(data)} bytes exceeds {MAX_FRAME}")
        return data

    def fields(self) -> dict[str, int | bytes] | Rejected:
        """The fixed payload fields of this type by name (see PAYLOADS)."""
        try:
            layout, names = PAYLOADS[MsgType(self.type)]
        except ValueError:
            return Rejected(RejectReason.UNKNOWN_TYPE, f"type {self.type:#04x}")
        if len(self.payload) < layout.size:
            return Rejected(RejectReason.SHORT, f"{MsgType(self.type).name} payload too short")
        return dict(zip(names, layout.unpack_from(self.payload), strict=True))


def decode_frame(data: bytes, device_id: bytes | None = None) -> EspNowFrame | Rejected:
    """Parse a received frame; drop wrong magic/version, another device, short auth frames."""
    try:
        data = bytes(data)
        if len(data) < HEADER.size:
            return Rejected(RejectReason.SHORT, f"{len(data)} bytes < header")
        magic, version, ftype, dev = HEADER.unpack_from(data)
        if magic != MAGIC:
            return Rejected(RejectReason.BAD_MAGIC, f"magic {magic:#04x}")
        if version != VERSION:
            return Rejected(RejectReason.BAD_VERSION, f"version {version}")
        if device_id is not None and dev != bytes(device_id):
            return Rejected(RejectReason.WRONG_DEVICE, f"device {dev.hex()}")
        if ftype in AUTH_TYPES:
            if len(data) < HEADER.size + AUTH.size:
                return Rejected(RejectReason.SHORT, "auth frame shorter than header + 12")
            key, token = AUTH.unpack_from(data, HEADER.size)
            return EspNowFrame(ftype, dev, data[HEADER.size + AUTH.size:], key, token)
        return EspNowFrame(ftype, dev, data[HEADER.size:])
    except Exception as exc:
        return Rejected(RejectReason.INTERNAL, f"{type(exc).__name__}: {exc}")


@dataclass(frozen=True)
class EspNowCommand:
    """A COMMAND payload: sub-type, fixed arguments and trailing data (SCRIPT_CHUNK)."""

    sub: int
    args: tuple[int | float, ...] = ()
    data: bytes = b""

    def pack(self) -> bytes:
        """COMMAND payload bytes (sub-type + arguments + data)."""
        layout = COMMAND_ARGS[CommandSub(self.sub)]
        args = tuple(f32(a) if isinstance(a, float) else a for a in self.args)
        return bytes([self.sub & 0xFF]) + layout.pack(*args) + bytes(self.data)

    def drive_vector(self) -> tuple[float, float, float] | None:
        """The motion vector DRIVE/DRIVE_VEC/STOP give (dir > 6 = Stop); None for others."""
        if self.sub == CommandSub.DRIVE:
            d, speed = self.args
            return drive_vector(int(d) if int(d) <= 6 else 0, float(speed))
        if self.sub == CommandSub.DRIVE_VEC:
            lon, lat, rot = (clamp_unit(float(a)) for a in self.args)
            return (lon, lat, rot)
        if self.sub == CommandSub.STOP:
            return (0.0, 0.0, 0.0)
        return None


def decode_command(payload: bytes) -> EspNowCommand | Rejected:
    """Parse a COMMAND payload; unknown sub-types and short arguments are rejected."""
    try:
        if not payload:
            return Rejected(RejectReason.SHORT, "empty COMMAND payload")
        try:
            sub = CommandSub(payload[0])
        except ValueError:
            return Rejected(RejectReason.UNKNOWN_TYPE, f"command sub-type {payload[0]:#04x}")
        layout = COMMAND_ARGS[sub]
        if len(payload) < 1 + layout.size:
            return Rejected(RejectReason.SHORT, f"{sub.name} arguments too short")
        return EspNowCommand(sub, layout.unpack_from(payload, 1), bytes(payload[1 + layout.size:]))
    except Exception as exc:
        return Rejected(RejectReason.INTERNAL, f"{type(exc).__name__}: {exc}")


def battery_percent(volts: float) -> int:
    """READ battery: linear 3.30 V = 0 % .. 4.20 V = 100 %, rounded, clamped to 0..100."""
    if math.isnan(volts):
        return 0
    pct = (volts - 3.30) / (4.20 - 3.30) * 100.0
    return int(min(100.0, max(0.0, math.floor(pct + 0.5))))


def hex_id_bytes(text: str) -> bytes:
    """A 16-hex-digit id/key string as 8 bytes, first pair first (EspNowService.cpp:26-38)."""
    return consumer_hex_id(text)
