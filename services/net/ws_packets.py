"""WebSocket binary packet layouts (WebWS.cpp:97-131, :213-367) and the robot->host packets.

All fields little-endian, packed, f32 = binary32. Layouts are data (`LAYOUTS`); each robot->host
packet is a small frozen dataclass with `pack()` (as the firmware's send helper builds it; None
where the helper sends nothing) and `unpack(frame)` (as the on-board UI parses it; a `Rejected`
instead of an exception). `decode_robot_binary` classifies like firmware/data/js/shared/ws.js.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

from services.config.c_numbers import f32
from services.net.rejection import Rejected, RejectReason
from services.util.c_float import to_int32, to_uint8, to_uint16, to_uint32

MAGIC_APRILTAGS = 0x4154  # "TA"
MAGIC_SCAN3D = 0x5343  # "CS"
MAGIC_SNAPSHOT = 0x494D  # "MI"
MAGIC_MAP_FULL = 0x4D41  # "AM"
MAGIC_MAP_DELTA = 0x4D44  # "DM"
MAGIC_CONTROL = 0x4242  # "BB"
MAGIC_VECTOR_XV = 0x5658  # "XV", firmware
MAGIC_VECTOR_LOWER_XV = 0x7678  # "xv", firmware
MAGIC_VECTOR_SEED = 0x5643  # "CV", the seed architecture's spelling
FIRMWARE_VECTOR_MAGICS = frozenset({MAGIC_VECTOR_XV, MAGIC_VECTOR_LOWER_XV})
VECTOR_MAGICS = FIRMWARE_VECTOR_MAGICS | {MAGIC_VECTOR_SEED}

AMBIGUOUS_LENGTHS = frozenset({20, 44, 76})
"""Lengths clients classify by length alone (pose, legacy LiDAR). The firmware's other helpers
can produce them (a 5-byte snapshot is 20 bytes, a 3-cell map delta 44): hazard H24, padded
only with the fix option ``h24``."""

MAX_APRILTAG_HITS = 4
MAX_SCAN3D_POINTS = 32


@dataclass(frozen=True)
class Layout:
    """A packet layout: optional magic, fixed header, optional repeated item."""

    name: str
    magic: int | None
    header: struct.Struct
    fields: tuple[str, ...]
    item: struct.Struct | None = None
    item_fields: tuple[str, ...] = ()


LAYOUTS: dict[str, Layout] = {layout.name: layout for layout in (
    Layout("pose", None, struct.Struct("<IIfff"), ("seq", "t_ms", "x_mm", "y_mm", "yaw_deg")),
    Layout("apriltags", MAGIC_APRILTAGS, struct.Struct("<HIIB"), ("magic", "seq", "t_ms", "n"),
           struct.Struct("<Bfffff"), ("id", "cx_px", "cy_px", "az_deg", "el_deg", "dist_mm")),
    Layout("lidar_a", None, struct.Struct("<IIBBH"), ("seq", "t_ms", "row", "vmask", "hz"),
           struct.Struct("<f"), ("xw then yw",)),
    Layout("scan3d", MAGIC_SCAN3D, struct.Struct("<HIIB"), ("magic", "seq", "t_ms", "n"),
           struct.Struct("<fff"), ("x", "y", "z")),
    Layout("snapshot", MAGIC_SNAPSHOT, struct.Struct("<HIIBI"),
           ("magic", "seq", "t_ms", "tag_id", "img_len"), struct.Struct("<B"), ("jpeg byte",)),
    Layout("map_full", MAGIC_MAP_FULL, struct.Struct("<HIIfffiiBBB"),
           ("magic", "seq", "t_ms", "robot_x_mm", "robot_y_mm", "robot_yaw_rad",
            "origin_x_mm", "origin_y_mm", "cell_mm", "nx", "ny"),
           struct.Struct("<B"), ("cell",)),
    Layout("map_delta", MAGIC_MAP_DELTA, struct.Struct("<HIIfffiiBBBH"),
           ("magic", "seq", "t_ms", "robot_x_mm", "robot_y_mm", "robot_yaw_rad",
            "origin_x_mm", "origin_y_mm", "cell_mm", "nx", "ny", "n_cells"),
           struct.Struct("<BBB"), ("row", "col", "value")),
    Layout("control", MAGIC_CONTROL, struct.Struct("<HIBf"), ("magic", "seq", "dir", "speed")),
    Layout("vector", MAGIC_VECTOR_XV, struct.Struct("<HIfff"),
           ("magic", "seq", "longitudinal", "lateral", "rotational")),
)}

POSE = LAYOUTS["pose"]
APRILTAGS = LAYOUTS["apriltags"]
LIDAR_A = LAYOUTS["lidar_a"]
SCAN3D = LAYOUTS["scan3d"]
SNAPSHOT = LAYOUTS["snapshot"]
MAP_FULL = LAYOUTS["map_full"]
MAP_DELTA = LAYOUTS["map_delta"]
CONTROL = LAYOUTS["control"]
VECTOR = LAYOUTS["vector"]
LIDAR_LENGTHS = {LIDAR_A.header.size + 8 * k: k for k in (4, 8)}  # 44 -> 4, 76 -> 8


def u8(v: float) -> int:
    """C cast to uint8_t (of an integer: its low bits; of a float: the chip's conversion)."""
    return v & 0xFF if isinstance(v, int) else to_uint8(v)


def u16(v: float) -> int:
    """C cast to uint16_t."""
    return v & 0xFFFF if isinstance(v, int) else to_uint16(v)


def u32(v: float) -> int:
    """C cast to uint32_t."""
    return v & 0xFFFFFFFF if isinstance(v, int) else to_uint32(v)


def i32(v: float) -> int:
    """C cast to int32_t (an integer wraps; a float truncates and saturates, NaN -> INT32_MAX)."""
    if isinstance(v, int):
        return ((v + 0x80000000) & 0xFFFFFFFF) - 0x80000000
    return to_int32(v)


def pad_if_ambiguous(data: bytes, pad: bool = True) -> bytes:
    """Fix h24: append one zero byte if the length would be read as a pose or LiDAR packet."""
    return data + b"\x00" if pad and len(data) in AMBIGUOUS_LENGTHS else data


def magic_of(frame: bytes) -> int | None:
    """The u16 at offset 0, or None for frames shorter than 2 bytes."""
    return int.from_bytes(frame[:2], "little") if len(frame) >= 2 else None


def _check(frame: bytes, layout: Layout) -> Rejected | None:
    if len(frame) < layout.header.size:
        return Rejected(RejectReason.SHORT, f"{layout.name}: {len(frame)} < "
                        f"{layout.header.size} header bytes")
    if layout.magic is not None and magic_of(frame) != layout.magic:
        return Rejected(RejectReason.BAD_MAGIC, f"{layout.name}: magic {magic_of(frame):#06x}")
    return None


def _short(layout: Layout, have: int, need: int) -> Rejected:
    return Rejected(RejectReason.SHORT, f"{layout.name}: {have} bytes, body needs {need}")


def _items(frame: bytes, layout: Layout, n: int) -> tuple[tuple, ...] | Rejected:
    """The ``n`` fixed-size items that follow ``layout``'s header, or a SHORT rejection."""
    item = layout.item
    assert item is not None
    start = layout.header.size
    need = start + item.size * n
    if len(frame) < need:
        return _short(layout, len(frame), need)
    return tuple(item.unpack_from(frame, start + item.size * i) for i in range(n))


def pose_yaw_deg(yaw_rad: float) -> float:
    """PoseBus yaw (rad) to the pose packet's degrees: rad2deg, no wrap (WiFiService.cpp:224).

    OdomService publishes yaw in [0, 2pi), so the packet carries [0, 360); protocol-ws.md
    section 2.1 says "within +-180", which the firmware does not do.
    """
    return f32(yaw_rad * 180.0 / math.pi)


@dataclass(frozen=True)
class PosePacket:
    """Pose, 20 bytes, no magic (WebWS.cpp:213-222)."""

    seq: int
    t_ms: int
    x_mm: float
    y_mm: float
    yaw_deg: float

    def pack(self) -> bytes:
        """The 20 bytes sent by the telemetry task."""
        return POSE.header.pack(u32(self.seq), u32(self.t_ms), f32(self.x_mm), f32(self.y_mm),
                                f32(self.yaw_deg))

    @classmethod
    def unpack(cls, frame: bytes) -> PosePacket | Rejected:
        """Parse a 20-byte pose."""
        if len(frame) != POSE.header.size:
            return Rejected(RejectReason.BAD_LENGTH, f"pose: {len(frame)} != 20 bytes")
        return cls(*POSE.header.unpack(frame))


@dataclass(frozen=True)
class AprilTagHit:
    """One tag hit: id, centre (px), bearing/elevation (deg, +right/+up), range (mm)."""

    id: int
    cx_px: float
    cy_px: float
    az_deg: float
    el_deg: float
    dist_mm: float

    def pack(self) -> bytes:
        """The 21-byte hit record."""
        return APRILTAGS.item.pack(u8(self.id), f32(self.cx_px), f32(self.cy_px),  # type: ignore[union-attr]
                                   f32(self.az_deg), f32(self.el_deg), f32(self.dist_mm))


@dataclass(frozen=True)
class AprilTagsPacket:
    """AprilTags 0x4154: 11 + 21*n bytes, n = 1..4 (WebWS.cpp:346-367)."""

    seq: int
    t_ms: int
    hits: tuple[AprilTagHit, ...]

    def pack(self) -> bytes | None:
        """The packet, hits clamped to 4; None (nothing sent) when there is no hit."""
        hits = self.hits[:MAX_APRILTAG_HITS]
        if not hits:
            return None
        head = APRILTAGS.header.pack(MAGIC_APRILTAGS, u32(self.seq), u32(self.t_ms), len(hits))
        return head + b"".join(h.pack() for h in hits)

    @classmethod
    def unpack(cls, frame: bytes) -> AprilTagsPacket | Rejected:
        """Parse; the body must hold n hits."""
        bad = _check(frame, APRILTAGS)
        if bad:
            return bad
        _, seq, t_ms, n = APRILTAGS.header.unpack_from(frame)
        items = _items(frame, APRILTAGS, n)
        if isinstance(items, Rejected):
            return items
        return cls(seq, t_ms, tuple(AprilTagHit(*v) for v in items))


@dataclass(frozen=True)
class LidarPacket:
    """Legacy LiDAR header A, 44 (k=4) or 76 (k=8) bytes, no magic (WebWS.cpp:224-250)."""

    seq: int
    t_ms: int
    row: int
    vmask: int
    hz: int
    xw: tuple[float, ...]
    yw: tuple[float, ...]

    def pack(self) -> bytes:
        """The packet; k must be 4 or 8 with as many y as x values."""
        k = len(self.xw)
        if k not in (4, 8) or len(self.yw) != k:
            raise ValueError("legacy LiDAR packets carry 4 or 8 (x, y) pairs")
        head = LIDAR_A.header.pack(u32(self.seq), u32(self.t_ms), u8(self.row), u8(self.vmask),
                                   u16(self.hz))
        return head + struct.pack(f"<{2 * k}f", *(f32(v) for v in (*self.xw, *self.yw)))

    @classmethod
    def unpack(cls, frame: bytes) -> LidarPacket | Rejected:
        """Parse a 44- or 76-byte packet."""
        k = LIDAR_LENGTHS.get(len(frame))
        if k is None:
            return Rejected(RejectReason.BAD_LENGTH, f"lidar: {len(frame)} not 44 or 76 bytes")
        seq, t_ms, row, vmask, hz = LIDAR_A.header.unpack_from(frame)
        vals = struct.unpack_from(f"<{2 * k}f", frame, LIDAR_A.header.size)
        return cls(seq, t_ms, row, vmask, hz, vals[:k], vals[k:])


@dataclass(frozen=True)
class Scan3DPacket:
    """Scan3D 0x5343: 11 + 12*n bytes, n clamped to 32 (WebWS.cpp:252-272)."""

    seq: int
    t_ms: int
    points: tuple[tuple[float, float, float], ...]

    def pack(self) -> bytes | None:
        """The packet (points clamped to 32); None when there is no point."""
        pts = self.points[:MAX_SCAN3D_POINTS]
        if not pts:
            return None
        head = SCAN3D.header.pack(MAGIC_SCAN3D, u32(self.seq), u32(self.t_ms), len(pts))
        item = SCAN3D.item
        assert item is not None
        return head + b"".join(item.pack(f32(x), f32(y), f32(z)) for x, y, z in pts)

    @classmethod
    def unpack(cls, frame: bytes) -> Scan3DPacket | Rejected:
        """Parse; the body must hold n points."""
        bad = _check(frame, SCAN3D)
        if bad:
            return bad
        _, seq, t_ms, n = SCAN3D.header.unpack_from(frame)
        pts = _items(frame, SCAN3D, n)
        if isinstance(pts, Rejected):
            return pts
        return cls(seq, t_ms, pts)


@dataclass(frozen=True)
class SnapshotPacket:
    """Snapshot 0x494D: 15 + jpeg_len bytes (WebWS.cpp:274-290)."""

    seq: int
    t_ms: int
    tag_id: int
    jpeg: bytes

    def pack(self, pad_ambiguous: bool = False) -> bytes | None:
        """The packet; None for an empty JPEG; sent unpadded as the firmware does (fix h24 pads)."""
        if not self.jpeg:
            return None
        head = SNAPSHOT.header.pack(MAGIC_SNAPSHOT, u32(self.seq), u32(self.t_ms),
                                    u8(self.tag_id), u32(len(self.jpeg)))
        return pad_if_ambiguous(head + bytes(self.jpeg), pad_ambiguous)

    @classmethod
    def unpack(cls, frame: bytes) -> SnapshotPacket | Rejected:
        """Parse; the body must hold img_len bytes."""
        bad = _check(frame, SNAPSHOT)
        if bad:
            return bad
        _, seq, t_ms, tag_id, img_len = SNAPSHOT.header.unpack_from(frame)
        need = SNAPSHOT.header.size + img_len
        if len(frame) < need:
            return _short(SNAPSHOT, len(frame), need)
        return cls(seq, t_ms, tag_id, bytes(frame[SNAPSHOT.header.size:need]))


@dataclass(frozen=True)
class MapHeader:
    """The common occupancy-map header fields (yaw in radians, unlike the pose packet)."""

    seq: int
    t_ms: int
    robot_x_mm: float
    robot_y_mm: float
    robot_yaw_rad: float
    origin_x_mm: int
    origin_y_mm: int
    cell_mm: int
    nx: int
    ny: int

    def packed_fields(self, magic: int) -> tuple[int | float, ...]:
        """Header values with C casts applied, in wire order."""
        return (magic, u32(self.seq), u32(self.t_ms), f32(self.robot_x_mm), f32(self.robot_y_mm),
                f32(self.robot_yaw_rad), i32(self.origin_x_mm), i32(self.origin_y_mm),
                u8(self.cell_mm), u8(self.nx), u8(self.ny))


@dataclass(frozen=True)
class MapFullPacket:
    """Occupancy map, full 0x4D41: 33 + nx*ny bytes, cell index = row*nx + col."""

    header: MapHeader
    cells: bytes

    def pack(self, pad_ambiguous: bool = False) -> bytes:
        """The packet; cells must be exactly nx*ny values 0..100 (fix h24 pads a 20/44/76)."""
        h = self.header
        if len(self.cells) != u8(h.nx) * u8(h.ny):
            raise ValueError("map cells must number nx * ny")
        data = MAP_FULL.header.pack(*h.packed_fields(MAGIC_MAP_FULL)) + bytes(self.cells)
        return pad_if_ambiguous(data, pad_ambiguous)

    @classmethod
    def unpack(cls, frame: bytes) -> MapFullPacket | Rejected:
        """Parse; the body must hold nx*ny cells."""
        bad = _check(frame, MAP_FULL)
        if bad:
            return bad
        head = MapHeader(*MAP_FULL.header.unpack_from(frame)[1:])
        need = MAP_FULL.header.size + head.nx * head.ny
        if len(frame) < need:
            return _short(MAP_FULL, len(frame), need)
        return cls(head, bytes(frame[MAP_FULL.header.size:need]))


@dataclass(frozen=True)
class MapDeltaPacket:
    """Occupancy map, delta 0x4D44: 35 + 3*n bytes of (row, col, value) changes."""

    header: MapHeader
    changes: tuple[tuple[int, int, int], ...]

    def pack(self, pad_ambiguous: bool = False) -> bytes | None:
        """The packet; None when there is no change; a 3-cell delta is 44 bytes (fix h24 pads)."""
        if not self.changes:
            return None
        if len(self.changes) > 0xFFFF:
            raise ValueError("a map delta carries at most 65535 cells")
        data = MAP_DELTA.header.pack(*self.header.packed_fields(MAGIC_MAP_DELTA),
                                     len(self.changes))
        item = MAP_DELTA.item
        assert item is not None
        data += b"".join(item.pack(u8(r), u8(c), u8(v)) for r, c, v in self.changes)
        return pad_if_ambiguous(data, pad_ambiguous)

    @classmethod
    def unpack(cls, frame: bytes) -> MapDeltaPacket | Rejected:
        """Parse; the body must hold n_cells changes."""
        bad = _check(frame, MAP_DELTA)
        if bad:
            return bad
        values = MAP_DELTA.header.unpack_from(frame)
        head, n = MapHeader(*values[1:-1]), values[-1]
        changes = _items(frame, MAP_DELTA, n)
        if isinstance(changes, Rejected):
            return changes
        return cls(head, changes)


RobotPacket = (PosePacket | AprilTagsPacket | LidarPacket | Scan3DPacket | SnapshotPacket
               | MapFullPacket | MapDeltaPacket)

# Classification order of the on-board UI (firmware/data/js/shared/ws.js:115-262):
# (minimum length, magic, parser); pose by length 20 and LiDAR by 44/76 are handled around it.
_BY_MAGIC: tuple[tuple[int, int, type], ...] = (
    (SCAN3D.header.size, MAGIC_SCAN3D, Scan3DPacket),
    (MAP_FULL.header.size, MAGIC_MAP_FULL, MapFullPacket),
    (MAP_DELTA.header.size, MAGIC_MAP_DELTA, MapDeltaPacket),
    (SNAPSHOT.header.size, MAGIC_SNAPSHOT, SnapshotPacket),
)


def decode_web_ui_binary(frame: bytes) -> PosePacket | LidarPacket | Rejected | None:
    """How software/web-ui reads a binary message: by length alone (protocol-ws.md 8.1).

    20 bytes -> pose, exactly 44 or 76 -> legacy LiDAR, anything else ignored (None). A packet
    of another kind with one of these lengths is misread (hazard H24).
    """
    frame = bytes(frame)
    if len(frame) == POSE.header.size:
        return PosePacket.unpack(frame)
    if len(frame) in LIDAR_LENGTHS:
        return LidarPacket.unpack(frame)
    return None


def decode_robot_binary(frame: bytes) -> RobotPacket | Rejected:
    """Classify and parse a robot->host binary message (length first, then magic)."""
    frame = bytes(frame)
    if len(frame) == POSE.header.size:
        return PosePacket.unpack(frame)
    magic = magic_of(frame)
    for min_len, known, packet in _BY_MAGIC:
        if len(frame) >= min_len and magic == known:
            return packet.unpack(frame)  # type: ignore[no-any-return]
    if len(frame) in LIDAR_LENGTHS:
        return LidarPacket.unpack(frame)
    if len(frame) >= APRILTAGS.header.size and magic == MAGIC_APRILTAGS:
        return AprilTagsPacket.unpack(frame)
    known_magics = {m for _, m, _ in _BY_MAGIC} | {MAGIC_APRILTAGS}
    if magic in known_magics:
        return Rejected(RejectReason.SHORT, f"magic {magic:#06x} with only {len(frame)} bytes")
    return Rejected(RejectReason.BAD_LENGTH if magic is None else RejectReason.BAD_MAGIC,
                    f"{len(frame)} bytes, no robot packet has this length/magic")
