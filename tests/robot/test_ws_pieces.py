"""Frame pieces as a live host posts and a session records them: the tap's pieces, their JSON
round trip, and a bad piece named when it is posted."""

from __future__ import annotations

import json
import struct

import pytest

from robot.live_robot import HostInput
from robot.ws_frames import FrameTap, host_event
from services.net.web_ws import WsPiece


def masked(opcode: int, payload: bytes, fin: bool = True) -> bytes:
    mask = b"\x11\x22\x33\x44"
    n = len(payload)
    head = bytes([(0x80 if fin else 0) | opcode])
    head += bytes([0x80 | n]) if n < 126 else bytes([0x80 | 126]) + struct.pack(">H", n)
    return head + mask + bytes(c ^ mask[i % 4] for i, c in enumerate(payload))


def test_pieces_per_received_chunk():
    tap = FrameTap()
    data = masked(1, b'{"log":1}') + masked(9, b"ping") + masked(2, b"\x42" * 300)
    assert [(p.final, p.opcode, p.index, p.length, p.whole) for p in tap.feed(data)] == [
        (True, 1, 0, 9, True), (True, 2, 0, 300, True)]  # the ping is the library's
    got = [p for i in range(0, len(data), 50) for p in tap.feed(data[i:i + 50])]
    assert b"".join(p.data for p in got if p.opcode == 2) == b"\x42" * 300
    assert [p.index for p in got if p.opcode == 2][:2] == [0, 50 - 15 - 10 - 8]  # headers
    frag = tap.feed(masked(1, b"ab", fin=False) + masked(0, b"cd"))
    assert [(p.final, p.opcode, p.whole) for p in frag] == [(False, 1, False), (True, 0, False)]
    assert host_event(got[0]) == '{"log":1}'


def test_a_piece_round_trips_a_session_and_becomes_a_wspiece():
    piece = FrameTap().feed(masked(2, b"\x42\x42" + b"\x00" * 9)[:9])[0]
    ev = host_event(piece)
    assert ev == {"final": True, "opcode": 2, "index": 0, "len": 11, "body": b"\x42\x42\x00"}
    inp = HostInput(5, 7, "data", 3, ev)
    back = HostInput.from_json(json.loads(json.dumps(inp.to_json())))
    assert back == inp
    p = WsPiece.from_host(back.data)
    assert (p.info.final, p.info.opcode, p.info.index, p.info.len, p.data) == (
        True, 2, 0, 11, b"\x42\x42\x00")


def test_a_bad_piece_is_named():
    with pytest.raises(ValueError, match="missing 'index'"):
        WsPiece.from_host({"final": True, "opcode": 2, "len": 3, "body": b"x"})
    with pytest.raises(ValueError, match="body is bytes, not str"):
        WsPiece.from_host({"final": True, "opcode": 2, "index": 0, "len": 3, "body": "x"})
