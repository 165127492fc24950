"""Robot->host WebSocket packets: literal byte vectors from the spec layouts, round trips, rules."""

from __future__ import annotations

import struct

import pytest

from services.net.rejection import Rejected, RejectReason
from services.net.ws_codec import decode_outgoing, encode_pose
from services.net.ws_packets import (
    LAYOUTS,
    AprilTagHit,
    AprilTagsPacket,
    LidarPacket,
    MapDeltaPacket,
    MapFullPacket,
    MapHeader,
    PosePacket,
    Scan3DPacket,
    SnapshotPacket,
    decode_robot_binary,
    decode_web_ui_binary,
    pose_yaw_deg,
)
from services.net.ws_text import BatteryText, CalibStatus, decode_robot_text

H = bytes.fromhex
ONE, TWO, THREE, FOUR = "0000803f", "00000040", "00004040", "00008040"  # 1.0 2.0 3.0 4.0 as f32 LE


def test_layout_sizes_match_the_spec():
    sizes = {n: layout.header.size for n, layout in LAYOUTS.items()}
    assert sizes == {"pose": 20, "apriltags": 11, "lidar_a": 12, "scan3d": 11, "snapshot": 15,
                     "map_full": 33, "map_delta": 35, "control": 11, "vector": 18}
    assert LAYOUTS["apriltags"].item.size == 21 and LAYOUTS["scan3d"].item.size == 12


def test_pose_vector():
    pkt = PosePacket(1, 100, 1.0, -2.0, 90.0)
    wire = H("01000000" "64000000" "0000803f" "000000c0" "0000b442")
    assert pkt.pack() == wire
    assert decode_robot_binary(wire) == pkt
    assert struct.pack("<IIfff", 1, 100, 1.0, -2.0, 90.0) == wire


def test_pose_from_bus_keeps_yaw_in_0_360_and_wraps_u32_fields():
    # the firmware sends rad2deg of the PoseBus yaw ([0, 2pi) from odom) with no wrap to +-180
    # (protocol-ws.md section 2.1 says "within +-180": the spec is wrong there)
    wire = encode_pose(2**32 + 5, 7, 0.0, 0.0, 3.0 * 3.141592653589793 / 2.0)  # 270 deg
    seq, t, _, _, yaw = struct.unpack("<IIfff", wire)
    assert seq == 5 and t == 7 and yaw == pytest.approx(270.0, abs=1e-4)
    assert pose_yaw_deg(0.1) == pytest.approx(5.729578, abs=1e-5)
    assert pose_yaw_deg(6.2) == pytest.approx(355.234, abs=1e-3)


def test_apriltags_vector():
    hit = AprilTagHit(7, 80.0, 60.0, -10.0, 0.5, 9999.0)
    pkt = AprilTagsPacket(2, 3, (hit,))
    wire = H("5441" "02000000" "03000000" "01"
             "07" "0000a042" "00007042" "000020c1" "0000003f" "003c1c46")
    assert len(wire) == 32
    assert pkt.pack() == wire
    assert decode_robot_binary(wire) == pkt


def test_apriltags_lengths_clamp_and_empty():
    hit = AprilTagHit(1, 0, 0, 0, 0, 0)
    assert [len(AprilTagsPacket(0, 0, (hit,) * n).pack()) for n in (1, 2, 3, 4, 6)] == \
        [32, 53, 74, 95, 95]
    assert AprilTagsPacket(0, 0, (hit,) * 6).pack()[10] == 4
    assert AprilTagsPacket(0, 0, ()).pack() is None


def test_lidar_vectors():
    pkt = LidarPacket(1, 2, 1, 0x0F, 15, (1.0, 2.0, 3.0, 4.0), (0.0,) * 4)
    wire = H("01000000" "02000000" "01" "0f" "0f00" + ONE + TWO + THREE + FOUR + "00" * 16)
    assert pkt.pack() == wire and len(wire) == 44
    assert decode_robot_binary(wire) == pkt
    pkt8 = LidarPacket(9, 9, 0, 0xFF, 30, (1.0,) * 8, (-1.0,) * 8)
    assert len(pkt8.pack()) == 76 and decode_robot_binary(pkt8.pack()) == pkt8
    with pytest.raises(ValueError):
        LidarPacket(0, 0, 0, 0, 0, (1.0,) * 5, (1.0,) * 5).pack()


def test_scan3d_vector_clamp_and_empty():
    pkt = Scan3DPacket(0, 0, ((1.0, 2.0, 3.0),))
    wire = H("4353" "00000000" "00000000" "01" + ONE + TWO + THREE)
    assert pkt.pack() == wire and decode_robot_binary(wire) == pkt
    many = Scan3DPacket(0, 0, ((0.0, 0.0, 0.0),) * 40).pack()
    assert len(many) == 11 + 12 * 32 and many[10] == 32
    assert Scan3DPacket(0, 0, ()).pack() is None


def test_snapshot_vector_and_empty():
    pkt = SnapshotPacket(1, 2, 5, b"\xff\xd8\xff")
    wire = H("4d49" "01000000" "02000000" "05" "03000000" "ffd8ff")
    assert pkt.pack() == wire and decode_robot_binary(wire) == pkt
    assert SnapshotPacket(1, 2, 5, b"").pack() is None


def _hdr(nx: int = 2, ny: int = 2) -> MapHeader:
    return MapHeader(1, 2, 0.0, 0.0, 0.0, -1600, -1600, 50, nx, ny)


MAP_HEAD = "01000000" "02000000" + "00000000" * 3 + "c0f9ffff" "c0f9ffff" "32"


def test_map_full_vector():
    pkt = MapFullPacket(_hdr(), bytes([0, 1, 2, 100]))
    wire = H("414d" + MAP_HEAD + "02" "02" "00010264")
    assert pkt.pack() == wire and len(wire) == 37
    assert decode_robot_binary(wire) == pkt
    with pytest.raises(ValueError):
        MapFullPacket(_hdr(), b"\x00").pack()


def test_map_delta_vector_and_empty():
    pkt = MapDeltaPacket(_hdr(64, 64), ((1, 2, 100),))
    wire = H("444d" + MAP_HEAD + "40" "40" "0100" "010264")
    assert pkt.pack() == wire and len(wire) == 38
    assert decode_robot_binary(wire) == pkt
    assert MapDeltaPacket(_hdr(), ()).pack() is None


def test_map_full_64x64_round_trip():
    cells = bytes(i % 101 for i in range(64 * 64))
    pkt = MapFullPacket(MapHeader(5, 6, 12.5, -3.0, 1.5, 0, 0, 50, 64, 64), cells)
    assert len(pkt.pack()) == 33 + 4096 and decode_robot_binary(pkt.pack()) == pkt


@pytest.mark.parametrize("pkt,natural", [
    (SnapshotPacket(0, 0, 0, b"12345"), 20),
    (SnapshotPacket(0, 0, 0, b"x" * 29), 44),
    (SnapshotPacket(0, 0, 0, b"x" * 61), 76),
    (MapDeltaPacket(_hdr(), ((0, 0, 1),) * 3), 44),
    (MapFullPacket(_hdr(1, 11), bytes(11)), 44),
    (MapFullPacket(_hdr(1, 43), bytes(43)), 76),
])
def test_ambiguous_lengths_are_sent_unpadded_and_fix_h24_pads(pkt, natural):
    assert len(pkt.pack()) == natural  # the firmware sends them as they are (hazard H24)
    padded = pkt.pack(pad_ambiguous=True)
    assert len(padded) == natural + 1 and padded[-1] == 0
    assert decode_robot_binary(padded) == pkt  # clients accept a longer body
    assert decode_web_ui_binary(padded) is None  # ignored, not misread


def test_h24_length_only_client_misreads_unpadded_packets():
    snap = SnapshotPacket(9, 1234, 3, b"\xff\xd8\x00\xff\xd9").pack()
    assert len(snap) == 20
    # software/web-ui (length alone) and the on-board UI (length 20 first) take it for a pose
    assert isinstance(decode_web_ui_binary(snap), PosePacket)
    assert isinstance(decode_robot_binary(snap), PosePacket)
    delta = MapDeltaPacket(_hdr(), ((1, 2, 100),) * 3).pack()
    assert len(delta) == 44
    wrong = decode_web_ui_binary(delta)
    assert isinstance(wrong, LidarPacket)  # a map delta drawn as a LiDAR scan
    assert isinstance(decode_robot_binary(delta), MapDeltaPacket)  # magic before 44/76


def test_unpadded_map_delta_of_44_bytes_reads_as_its_magic_first():
    # the on-board UI checks magics before the 44/76 LiDAR lengths
    raw = MapDeltaPacket(_hdr(), ((0, 0, 1),) * 3).pack()
    assert isinstance(decode_robot_binary(raw), MapDeltaPacket)


@pytest.mark.parametrize("wire,reason", [
    (H("4353" "00000000" "00000000" "02") + bytes(12), RejectReason.SHORT),  # 2 points, 1 sent
    (H("5441" "00000000" "00000000" "02") + bytes(21), RejectReason.SHORT),
    (H("4d49" "00000000" "00000000" "00" "0a000000") + b"abc", RejectReason.SHORT),
    (MapFullPacket(_hdr(), bytes(4)).pack()[:33], RejectReason.SHORT),  # 2x2 map, no cells
    (MapDeltaPacket(_hdr(), ((1, 1, 1),) * 2).pack()[:40], RejectReason.SHORT),
    (H("5441") + bytes(5), RejectReason.SHORT),
    (b"", RejectReason.BAD_LENGTH),
    (b"\x01", RejectReason.BAD_LENGTH),
    (H("1234") + bytes(30), RejectReason.BAD_MAGIC),
])
def test_robot_binary_rejections(wire, reason):
    res = decode_robot_binary(wire)
    assert isinstance(res, Rejected) and res.reason is reason


def test_battery_text_exact():
    assert BatteryText(3.7).encode() == '{"battery_volts":3.70}'
    assert BatteryText(4.196).encode() == '{"battery_volts":4.20}'
    assert decode_robot_text('{"battery_volts":3.70}') == BatteryText(3.7)


@pytest.mark.parametrize("status,text", [
    (CalibStatus("running", "forward", 5),
     '{"calib_status":"running","phase":"forward","progress":5}'),
    (CalibStatus("done", k_lin_fwd=250.04, k_lin_lat=-80.0, k_rot=3.14159),
     '{"calib_status":"done","k_lin_fwd":250.0,"k_lin_lat":-80.0,"k_rot":3.1416}'),
    (CalibStatus("error", msg="no tag — check"), '{"calib_status":"error","msg":"no tag — check"}'),
    (CalibStatus("idle"), '{"calib_status":"idle"}'),
])
def test_calib_status_text(status, text):
    assert status.encode() == text
    back = decode_outgoing(text)
    assert isinstance(back, CalibStatus) and back.status == status.status
    assert back.encode() == text


def test_robot_text_rejections():
    assert decode_robot_text("not json").reason is RejectReason.BAD_JSON
    assert decode_robot_text("[1]").reason is RejectReason.UNRECOGNISED_TEXT
    assert decode_robot_text('{"x":1}').reason is RejectReason.UNRECOGNISED_TEXT
    assert decode_outgoing(123).reason is RejectReason.BAD_TYPE  # type: ignore[arg-type]
