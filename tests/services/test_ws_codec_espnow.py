"""ESP-NOW frames (protocol-ws.md section 6): header/auth layout, drops, commands."""

from __future__ import annotations

import pytest

from services.net.espnow_protocol import (
    CommandSub,
    EspNowCommand,
    EspNowFrame,
    MsgType,
    battery_percent,
    decode_command,
    decode_frame,
    hex_id_bytes,
)
from services.net.rejection import Rejected, RejectReason

DEV = bytes.fromhex("0011223344556677")
KEY = bytes.fromhex("8899aabbccddeeff")
H = bytes.fromhex


def test_beacon_literal():
    frame = EspNowFrame(MsgType.BEACON, DEV, H("01" "4b" "0100"))
    wire = H("b6" "01" "01" "0011223344556677" "01" "4b" "0100")
    assert frame.pack() == wire
    back = decode_frame(wire)
    assert back == frame and back.fields() == {"status": 1, "battery_pct": 75, "fw": 1}


def test_command_drive_literal_with_auth():
    payload = EspNowCommand(CommandSub.DRIVE, (1, 0.5)).pack()
    frame = EspNowFrame(MsgType.COMMAND, DEV, payload, KEY, 0x01020304)
    wire = H("b6" "01" "30" "0011223344556677" "8899aabbccddeeff" "04030201" "01" "01" "0000003f")
    assert frame.pack() == wire
    back = decode_frame(wire, device_id=DEV)
    assert back.pairing_key == KEY and back.session_token == 0x01020304
    cmd = decode_command(back.payload)
    assert cmd == EspNowCommand(CommandSub.DRIVE, (1, 0.5)) and cmd.drive_vector() == (0.5, 0, 0)


@pytest.mark.parametrize("wire,reason", [
    (H("b6" "01" "01") + DEV[:7], RejectReason.SHORT),
    (H("b7" "01" "01") + DEV, RejectReason.BAD_MAGIC),
    (H("b6" "02" "01") + DEV, RejectReason.BAD_VERSION),
    (H("b6" "01" "40") + DEV + KEY + b"\x00\x00\x00", RejectReason.SHORT),  # auth < 12 bytes
])
def test_dropped_frames(wire, reason):
    res = decode_frame(wire)
    assert isinstance(res, Rejected) and res.reason is reason


def test_other_device_dropped_probe_too():
    wire = EspNowFrame(MsgType.PROBE, bytes(8)).pack()
    assert decode_frame(wire, device_id=DEV).reason is RejectReason.WRONG_DEVICE
    assert isinstance(decode_frame(wire), EspNowFrame)


def test_drive_dir_above_six_is_stop_and_vectors_clamped():
    assert EspNowCommand(CommandSub.DRIVE, (9, 0.5)).drive_vector() == (0.0, 0.0, 0.0)
    assert EspNowCommand(CommandSub.DRIVE_VEC, (2.0, -3.0, 0.5)).drive_vector() == (1, -1, 0.5)
    assert EspNowCommand(CommandSub.STOP).drive_vector() == (0.0, 0.0, 0.0)


def test_command_short_and_unknown():
    assert decode_command(H("02") + bytes(8)).reason is RejectReason.SHORT
    assert decode_command(H("99")).reason is RejectReason.UNKNOWN_TYPE
    chunk = decode_command(H("41" "0300") + b"data")
    assert chunk.args == (3,) and chunk.data == b"data"


def test_frame_size_limit():
    with pytest.raises(ValueError):
        EspNowFrame(MsgType.SCRIPT_LOG, DEV, b"x" * 240).pack()


@pytest.mark.parametrize("v,pct", [(3.30, 0), (4.20, 100), (3.75, 50), (3.0, 0), (4.5, 100)])
def test_battery_percent(v, pct):
    assert battery_percent(v) == pct


def test_hex_id_first_pair_first():
    assert hex_id_bytes("0011223344556677") == DEV
