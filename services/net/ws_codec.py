"""WebWS codec: host->robot frames (binary control/vector, text commands) and the entry points.

`decode_incoming(frame)` is what the async_tcp WebSocket handler calls (WebWS.cpp:91-148): it
returns a typed command or a typed `Rejected` and never raises. Binary: only 11 bytes with magic
0x4242 and 18 bytes with 0x5658/0x7678 (and the seed's 0x5643) are acted on. Frames that are
not whole unfragmented messages are ignored; a split frame is decoded from its first piece only.
Commands arriving while a sleep entry is in progress must be dropped by the caller; a
`TextVector` goes to the same vector callback as a binary vector, with its sleep-entry guard.
"""

from __future__ import annotations

from dataclasses import dataclass

from services.core.drive_defs import DriveDir, drive_dir, drive_vector
from services.net.rejection import Rejected, RejectReason
from services.net.ws_packets import (
    CONTROL,
    FIRMWARE_VECTOR_MAGICS,
    MAGIC_CONTROL,
    MAGIC_VECTOR_SEED,
    MAGIC_VECTOR_XV,
    VECTOR,
    AprilTagHit,
    AprilTagsPacket,
    LidarPacket,
    MapDeltaPacket,
    MapFullPacket,
    MapHeader,
    PosePacket,
    RobotPacket,
    Scan3DPacket,
    SnapshotPacket,
    decode_robot_binary,
    f32,
    magic_of,
    pose_yaw_deg,
    u8,
    u32,
)
from services.net.ws_text import (
    BatteryText,
    CalibStatus,
    RobotText,
    TextCalibrate,
    TextCamera,
    TextCmdIgnored,
    TextCommand,
    TextSettings,
    TextVector,
    decode_robot_text,
    parse_text_command,
)

__all__ = [
    "AprilTagHit", "AprilTagsPacket", "BatteryText", "CalibStatus", "ControlFrame", "Incoming",
    "LidarPacket", "MapDeltaPacket", "MapFullPacket", "MapHeader", "PosePacket", "Rejected",
    "RejectReason", "RobotPacket", "RobotText", "Scan3DPacket", "SnapshotPacket",
    "TextCalibrate", "TextCamera", "TextCmdIgnored", "TextCommand", "TextSettings",
    "TextVector", "VectorFrame", "decode_incoming", "decode_outgoing", "encode_control",
    "encode_pose", "encode_vector",
]


@dataclass(frozen=True)
class ControlFrame:
    """Legacy control 0x4242, exactly 11 bytes: seq (ignored), dir u8, speed f32."""

    seq: int
    dir: int
    speed: float

    def pack(self) -> bytes:
        """The 11 bytes a client sends."""
        return CONTROL.header.pack(MAGIC_CONTROL, u32(self.seq), u8(self.dir), f32(self.speed))

    @property
    def drive_dir(self) -> DriveDir | None:
        """The direction, or None for dir > 6 (the previous command stays in force)."""
        return drive_dir(self.dir)

    def vector(self) -> tuple[float, float, float] | None:
        """The (longitudinal, lateral, rotational) command MotionService derives, or None."""
        return drive_vector(self.dir, self.speed)


@dataclass(frozen=True)
class VectorFrame:
    """Motion vector, exactly 18 bytes: magic, seq (ignored), three f32 (NaN not checked)."""

    magic: int
    seq: int
    longitudinal: float
    lateral: float
    rotational: float

    def pack(self) -> bytes:
        """The 18 bytes a client sends."""
        return VECTOR.header.pack(self.magic & 0xFFFF, u32(self.seq), f32(self.longitudinal),
                                  f32(self.lateral), f32(self.rotational))

    @property
    def seed_magic(self) -> bool:
        """True for the seed architecture's 0x5643 (the real firmware ignores it)."""
        return self.magic == MAGIC_VECTOR_SEED


Incoming = ControlFrame | VectorFrame | TextCommand


def encode_control(seq: int, dir: int, speed: float) -> bytes:
    """Host->robot legacy control frame."""
    return ControlFrame(seq, dir, speed).pack()


def encode_vector(seq: int, longitudinal: float, lateral: float, rotational: float,
                  magic: int = MAGIC_VECTOR_XV) -> bytes:
    """Host->robot vector frame (default magic "XV")."""
    return VectorFrame(magic, seq, longitudinal, lateral, rotational).pack()


def encode_pose(seq: int, t_ms: int, x_mm: float, y_mm: float, yaw_rad: float) -> bytes:
    """The telemetry pose packet from a PoseBus pose (yaw rad2deg: [0, 360) from odom)."""
    return PosePacket(seq, t_ms, x_mm, y_mm, pose_yaw_deg(yaw_rad)).pack()


def _decode_binary(data: bytes, accept_seed_magic: bool) -> Incoming | Rejected:
    n = len(data)
    if n == 0:
        return Rejected(RejectReason.EMPTY, "empty binary frame")
    magic = magic_of(data)
    if n == CONTROL.header.size:
        if magic != MAGIC_CONTROL:
            return Rejected(RejectReason.BAD_MAGIC, f"11-byte frame with magic {magic:#06x}")
        _, seq, d, speed = CONTROL.header.unpack(data)
        return ControlFrame(seq, d, speed)
    if n == VECTOR.header.size:
        ok = magic in FIRMWARE_VECTOR_MAGICS or (accept_seed_magic and magic == MAGIC_VECTOR_SEED)
        if not ok:
            return Rejected(RejectReason.BAD_MAGIC, f"18-byte frame with magic {magic:#06x}")
        return VectorFrame(*VECTOR.header.unpack(data))
    return Rejected(RejectReason.BAD_LENGTH, f"binary frame of {n} bytes (only 11 and 18 are used)")


def _decode(frame: object, fin: bool, continuation: bool, index: int, text: bool | None,
            accept_seed_magic: bool) -> Incoming | Rejected:
    if not isinstance(frame, bytes | bytearray | memoryview | str):
        return Rejected(RejectReason.BAD_TYPE, f"frame of type {type(frame).__name__}")
    if continuation:
        return Rejected(RejectReason.CONTINUATION, "continuation frame")
    if not fin:
        return Rejected(RejectReason.FRAGMENTED, "FIN clear: fragmented message")
    if index != 0:
        return Rejected(RejectReason.NOT_FIRST_PIECE, f"piece at offset {index} of a split frame")
    if isinstance(frame, str):
        return parse_text_command(frame)
    data = bytes(frame)
    if text:
        return parse_text_command(data.decode("latin-1"))
    return _decode_binary(data, accept_seed_magic)


def decode_incoming(frame: bytes | str, *, fin: bool = True, continuation: bool = False,
                    index: int = 0, text: bool | None = None,
                    accept_seed_magic: bool = True) -> Incoming | Rejected:
    """Decode one host->robot WebSocket piece: `str` (or text=True bytes) is text, else binary."""
    try:
        return _decode(frame, fin, continuation, index, text, accept_seed_magic)
    except Exception as exc:  # the boundary promise: never raise; tests assert this never happens
        return Rejected(RejectReason.INTERNAL, f"{type(exc).__name__}: {exc}")


def decode_outgoing(frame: bytes | str) -> RobotPacket | RobotText | Rejected:
    """Decode a robot->host message (host clients and tests); never raises."""
    try:
        if isinstance(frame, str):
            return decode_robot_text(frame)
        if isinstance(frame, bytes | bytearray | memoryview):
            return decode_robot_binary(bytes(frame))
        return Rejected(RejectReason.BAD_TYPE, f"frame of type {type(frame).__name__}")
    except Exception as exc:
        return Rejected(RejectReason.INTERNAL, f"{type(exc).__name__}: {exc}")
