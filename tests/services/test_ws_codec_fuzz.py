"""Property tests: no decoder raises on arbitrary input; encoders and decoders agree."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from services.config.c_numbers import f32
from services.net.espnow_protocol import decode_command, decode_frame
from services.net.rejection import Rejected, RejectReason
from services.net.ws_codec import (
    ControlFrame,
    VectorFrame,
    decode_incoming,
    decode_outgoing,
    encode_control,
    encode_vector,
)
from services.net.ws_packets import VECTOR_MAGICS, AprilTagHit, AprilTagsPacket, PosePacket

FAST = settings(max_examples=300, deadline=None)

KEYWORDS = ['"log"', "lat", "rot:", '"cmd"', '"calibrate"', "cancel", '"camera"', '"on"',
            '"cv"', '"blob"', '"field_centric":', "true", '"servo1"', '"buzzer"', '"r"', '"g"',
            '"b"', ":", " ", "\"", "-", "1e9", "nan", "inf", ".", "e", "\x00", "{", "}", "9" * 30]
texty = st.lists(st.one_of(st.sampled_from(KEYWORDS), st.text(max_size=5)), max_size=25).map(
    "".join)


def not_internal(res: object) -> bool:
    return not (isinstance(res, Rejected) and res.reason is RejectReason.INTERNAL)


@FAST
@given(st.binary(max_size=64), st.booleans(), st.booleans(), st.integers(-3, 3))
def test_decode_incoming_never_raises_on_bytes(data, fin, cont, index):
    assert not_internal(decode_incoming(data, fin=fin, continuation=cont, index=index))
    assert not_internal(decode_incoming(data, text=True))


@FAST
@given(st.one_of(st.text(max_size=200), texty))
def test_decode_incoming_never_raises_on_text(text):
    assert not_internal(decode_incoming(text))


@FAST
@given(st.sampled_from([0x4242, *VECTOR_MAGICS]), st.binary(min_size=9, max_size=16))
def test_near_valid_binary_frames(magic, body):
    res = decode_incoming(magic.to_bytes(2, "little") + body)
    assert not_internal(res)
    if len(body) == 9 and magic == 0x4242:
        assert isinstance(res, ControlFrame)
    if len(body) == 16 and magic in VECTOR_MAGICS:
        assert isinstance(res, VectorFrame)


@FAST
@given(st.binary(max_size=200))
def test_decode_outgoing_and_espnow_never_raise(data):
    assert not_internal(decode_outgoing(data))
    assert not_internal(decode_outgoing(data.decode("latin-1")))
    assert not_internal(decode_frame(data))
    assert not_internal(decode_command(data))


floats32 = st.floats(width=32, allow_nan=False)


@FAST
@given(st.integers(0, 2**32 - 1), st.integers(0, 255), floats32)
def test_control_round_trip(seq, d, speed):
    assert decode_incoming(encode_control(seq, d, speed)) == ControlFrame(seq, d, speed)


@FAST
@given(st.integers(0, 2**32 - 1), floats32, floats32, floats32,
       st.sampled_from(sorted(VECTOR_MAGICS)))
def test_vector_round_trip(seq, a, b, c, magic):
    assert decode_incoming(encode_vector(seq, a, b, c, magic)) == VectorFrame(magic, seq, a, b, c)


@FAST
@given(st.integers(0, 2**32 - 1), st.integers(0, 2**32 - 1), floats32, floats32, floats32)
def test_pose_round_trip(seq, t, x, y, yaw):
    pkt = PosePacket(seq, t, x, y, yaw)
    assert decode_outgoing(pkt.pack()) == pkt


@FAST
@given(st.lists(st.tuples(st.integers(0, 255), floats32, floats32, floats32, floats32, floats32),
                min_size=1, max_size=4))
def test_apriltags_round_trip(hits):
    pkt = AprilTagsPacket(1, 2, tuple(AprilTagHit(*h) for h in hits))
    assert decode_outgoing(pkt.pack()) == pkt


@FAST
@given(st.floats(allow_nan=True, allow_infinity=True))
def test_text_vector_number_round_trip(x):
    res = decode_incoming(f'{{"rot":{x!r}}}')
    if math.isnan(x):
        assert math.isnan(res.rotational)
    else:
        assert res.rotational == f32(x)
