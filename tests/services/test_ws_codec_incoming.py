"""Host->robot WebSocket frames: binary control/vector, text commands, malformed input (2.4-2.6)."""

from __future__ import annotations

import math
import struct
from fractions import Fraction

import pytest

from services.core.drive_defs import DriveDir
from services.net.rejection import Rejected, RejectReason
from services.net.ws_codec import (
    ControlFrame,
    TextCalibrate,
    TextCamera,
    TextCmdIgnored,
    TextSettings,
    TextVector,
    VectorFrame,
    decode_incoming,
    encode_control,
    encode_vector,
)
from services.net.ws_packets import MAGIC_VECTOR_LOWER_XV, MAGIC_VECTOR_SEED
from services.net.ws_text import (
    text_buzzer,
    text_calibrate,
    text_camera,
    text_led,
    text_motion_flags,
    text_servo,
    text_vector,
)

H = bytes.fromhex


def rejected(res, reason):
    return isinstance(res, Rejected) and res.reason is reason


def test_control_vector_literal():
    wire = H("4242" "07000000" "01" "0000003f")
    assert encode_control(7, 1, 0.5) == wire
    assert decode_incoming(wire) == ControlFrame(7, 1, 0.5)


@pytest.mark.parametrize("magic_hex,magic", [("5856", 0x5658), ("7876", 0x7678), ("4356", 0x5643)])
def test_vector_literals_all_magics(magic_hex, magic):
    wire = H(magic_hex + "00000000" "0000003f" "000080be" "0000803f")
    assert encode_vector(0, 0.5, -0.25, 1.0, magic=magic) == wire
    res = decode_incoming(wire)
    assert res == VectorFrame(magic, 0, 0.5, -0.25, 1.0)
    assert res.seed_magic is (magic == MAGIC_VECTOR_SEED)


def test_seed_magic_can_be_refused_like_the_real_firmware():
    wire = encode_vector(0, 1, 0, 0, magic=MAGIC_VECTOR_SEED)
    assert rejected(decode_incoming(wire, accept_seed_magic=False), RejectReason.BAD_MAGIC)
    lower = encode_vector(0, 1, 0, 0, magic=MAGIC_VECTOR_LOWER_XV)
    assert isinstance(decode_incoming(lower, accept_seed_magic=False), VectorFrame)


@pytest.mark.parametrize("d,speed,vec", [
    (DriveDir.STOP, 0.7, (0.0, 0.0, 0.0)),
    (DriveDir.FWD, 0.5, (0.5, 0.0, 0.0)),
    (DriveDir.BACK, 0.5, (-0.5, 0.0, 0.0)),
    (DriveDir.STRAFE_L, 0.5, (0.0, -0.5, 0.0)),
    (DriveDir.STRAFE_R, 0.5, (0.0, 0.5, 0.0)),
    (DriveDir.TURN_L, 0.5, (0.0, 0.0, 0.5)),
    (DriveDir.TURN_R, 0.5, (0.0, 0.0, -0.5)),
    (DriveDir.FWD, 3.0, (1.0, 0.0, 0.0)),
    (DriveDir.BACK, -2.0, (1.0, 0.0, 0.0)),
])
def test_control_dir_mapping(d, speed, vec):
    res = decode_incoming(encode_control(1, d, speed))
    assert res.drive_dir is d and res.vector() == vec


def test_control_dir_above_six_changes_nothing_and_nan_passes():
    res = decode_incoming(encode_control(1, 7, 0.5))
    assert isinstance(res, ControlFrame) and res.drive_dir is None and res.vector() is None
    lon = decode_incoming(encode_control(1, 1, math.nan)).vector()[0]
    assert math.isnan(lon)
    vec = decode_incoming(encode_vector(0, math.nan, math.inf, -0.0))
    assert math.isnan(vec.longitudinal) and vec.lateral == math.inf  # not checked by the codec


@pytest.mark.parametrize("n", [1, 2, 10, 12, 17, 19, 20, 44, 100])
def test_other_binary_lengths_ignored(n):
    assert rejected(decode_incoming(H("4242") + bytes(n - 2) if n >= 2 else b"\x42"),
                    RejectReason.BAD_LENGTH)


def test_wrong_magic_at_valid_lengths_ignored():
    assert rejected(decode_incoming(H("5856") + bytes(9)), RejectReason.BAD_MAGIC)  # 11 bytes
    assert rejected(decode_incoming(H("4242") + bytes(16)), RejectReason.BAD_MAGIC)  # 18 bytes
    assert rejected(decode_incoming(b""), RejectReason.EMPTY)


def test_fragmented_and_continuation_and_split_frames():
    wire = encode_vector(0, 1, 0, 0)
    assert rejected(decode_incoming(wire, fin=False), RejectReason.FRAGMENTED)
    assert rejected(decode_incoming(wire, continuation=True), RejectReason.CONTINUATION)
    assert rejected(decode_incoming(wire[10:], index=10), RejectReason.NOT_FIRST_PIECE)
    assert rejected(decode_incoming(wire[:10]), RejectReason.BAD_LENGTH)  # first piece only
    first = decode_incoming('{"log":0.5,"lat":0.25,"ro')  # text truncated to its first piece
    assert first == TextVector(0.5, 0.25, 0.0, ("log", "lat", None))


def test_bad_types_rejected():
    assert rejected(decode_incoming(None), RejectReason.BAD_TYPE)  # type: ignore[arg-type]
    assert rejected(decode_incoming(12), RejectReason.BAD_TYPE)  # type: ignore[arg-type]


# --- text -------------------------------------------------------------------------------

@pytest.mark.parametrize("text,vec", [
    ('{"log":0.5,"lat":0,"rot":-0.2}', (0.5, 0.0, -0.2)),
    ('{"longitudinal":1,"lateral":-1,"rotational":0.5}', (1.0, -1.0, 0.5)),
    ('{"long": 0.25}', (0.25, 0.0, 0.0)),
    ('{"vx":1e-1,"vy":-2,"omega":inf}', (0.1, -2.0, math.inf)),
    ('rot:   +.5', (0.0, 0.0, 0.5)),
    ('{"rot":"0.5","omega":0.3}', (0.0, 0.0, 0.3)),  # quoted value fails, next alias tried
])
def test_text_vectors(text, vec):
    res = decode_incoming(text)
    assert isinstance(res, TextVector)
    got = (res.longitudinal, res.lateral, res.rotational)
    assert got == pytest.approx(vec, abs=1e-7)


def test_text_vector_values_are_float32():
    res = decode_incoming('{"log":0.1}')
    assert res.longitudinal == struct.unpack("<f", struct.pack("<f", 0.1))[0]


def test_text_vector_rounds_once_like_strtof():
    # 1 + 2**-24 + 2**-80 lies just above a float32 midpoint: via double it would tie to 1.0
    exact = Fraction(1) + Fraction(1, 2**24) + Fraction(1, 2**80)
    digits = str(exact.numerator * 10**80 // exact.denominator)
    text = digits[0] + "." + digits[1:]
    assert float(Fraction(text)) == 1 + 2**-24  # the double is the midpoint
    res = decode_incoming('{"rot":' + text + "}")
    assert res.rotational == 1 + 2**-23


def test_quoted_vector_value_is_not_a_vector():
    assert rejected(decode_incoming('{"rot":"0.5"}'), RejectReason.UNRECOGNISED_TEXT)


def test_substring_keys_hijack_other_messages():
    res = decode_incoming('{"translation_mode":1,"servo1":90}')  # "lat" inside translation
    assert res == TextVector(0.0, 1.0, 0.0, (None, "lat", None))
    res = decode_incoming('{"dialog":3}')  # "log" inside dialog
    assert isinstance(res, TextVector) and res.longitudinal == 3.0


def test_calibrate_start_and_cancel_anywhere():
    assert decode_incoming(text_calibrate()) == TextCalibrate(cancel=False)
    assert decode_incoming(text_calibrate(cancel=True)) == TextCalibrate(cancel=True)
    assert decode_incoming('{"cmd":"calibrate","cancel":false}') == TextCalibrate(cancel=True)
    assert decode_incoming('{"cmd":"calibrate","note":"cancelled"}') == TextCalibrate(True)


@pytest.mark.parametrize("cmd", ["reset_pose", "start_loc_sweep", "stop_loc_sweep", "anything"])
def test_other_cmds_are_noops_and_stop_dispatch(cmd):
    res = decode_incoming(f'{{"cmd":"{cmd}","servo1":10,"field_centric":true}}')
    assert isinstance(res, TextCmdIgnored)


@pytest.mark.parametrize("text,power,consumer", [
    (text_camera(True), "on", None),
    (text_camera(False), "off", None),
    (text_camera(True, "blob"), "on", "blob"),
    ('{"camera":"on","cv":"face","x":"apriltag"}', "on", "apriltag"),  # list order wins
    ('{"camera":"x","cv":"nothing"}', None, None),
    ('{"camera":"on","cv":"none"}', "on", "none"),
])
def test_camera(text, power, consumer):
    assert decode_incoming(text) == TextCamera(power, consumer)


def test_cv_needs_camera_key():
    assert rejected(decode_incoming('{"cv":"blob"}'), RejectReason.UNRECOGNISED_TEXT)


@pytest.mark.parametrize("text,fc,hh", [
    (text_motion_flags(True, False), True, False),
    ('{"field_centric":   false}', False, None),
    ('{"field_centric" :true}', None, None),  # ':' must follow the key
    ('{"field_centric":True}', None, None),  # literal lower-case only
    ('{"heading_hold_enabled":true}', None, True),
])
def test_motion_booleans(text, fc, hh):
    res = decode_incoming(text)
    if fc is None and hh is None:
        assert rejected(res, RejectReason.UNRECOGNISED_TEXT)
    else:
        assert isinstance(res, TextSettings)
        assert (res.field_centric, res.heading_hold_enabled) == (fc, hh)


def test_actuators():
    assert decode_incoming(text_servo(1, 90)) == TextSettings(servo1=90.0)
    assert decode_incoming('{"servo2": "45.5"}') == TextSettings(servo2=45.5)  # quoted ok
    assert decode_incoming(text_buzzer(2000)) == TextSettings(buzzer=2000)
    assert decode_incoming('{"buzzer":1500.9}') == TextSettings(buzzer=1500)  # fraction ignored
    assert decode_incoming(text_led(255, 0, 300)) == TextSettings(led=(255, 0, 300))  # raw
    assert rejected(decode_incoming('{"led":{"r":1,"g":2}}'), RejectReason.UNRECOGNISED_TEXT)
    both = decode_incoming('{"field_centric":true,"servo1":10,"buzzer":0,"r":1,"g":2,"b":3}')
    assert both == TextSettings(True, None, 10.0, None, 0, (1, 2, 3))


def test_text_nul_empty_and_unknown():
    assert rejected(decode_incoming(""), RejectReason.EMPTY)
    assert rejected(decode_incoming("\x00{\"log\":1}"), RejectReason.EMPTY)
    assert decode_incoming('{"servo1":5}\x00{"log":1}') == TextSettings(servo1=5.0)
    assert rejected(decode_incoming("hello"), RejectReason.UNRECOGNISED_TEXT)


def test_text_as_bytes():
    res = decode_incoming(b'{"log":0.5}', text=True)
    assert isinstance(res, TextVector) and res.longitudinal == 0.5


def test_text_vector_builder_matches_on_board_ui():
    assert text_vector(0.5, 0, -0.25) == '{"log":0.5,"lat":0,"rot":-0.25}'
    assert decode_incoming(text_vector(0.5, 0, -0.25)) == TextVector(0.5, 0.0, -0.25,
                                                                     ("log", "lat", "rot"))
