"""Damaged traces with valid CRCs: a TraceError when read, never a traceback; no code unmarshalled.

Issue 20 §5: a chunk whose checksum is right but whose content has the wrong record types (a
TABL that is a list, fields of the wrong type, a marshalled code object in an EVTF) must be
reported as a corrupt trace.
"""

from __future__ import annotations

import json
import marshal
import struct
import zlib
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from emu.trace import TraceError, record
from emu.trace import format as F
from emu.trace.reader import Trace
from tests.trace import programs as P

_CHUNK = struct.Struct("<4sIII")


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> bytes:
    path = Path(tmp_path_factory.mktemp("bad")) / "t.bbtrace"
    record(P.small_known, 20, path=path)
    return path.read_bytes()


def _split(data: bytes) -> tuple[bytes, list[list]]:
    """(magic+header bytes, [[tag, n, payload], ...])."""
    n = struct.unpack_from("<I", data, len(F.MAGIC) + 4)[0]
    at = len(F.MAGIC) + 8 + n
    head, chunks = data[:at], []
    while at < len(data):
        tag, count, length, _crc = _CHUNK.unpack_from(data, at)
        at += _CHUNK.size
        chunks.append([tag, count, data[at:at + length]])
        at += length
    return head, chunks


def _join(head: bytes, chunks: list[list]) -> bytes:
    return head + b"".join(F.chunk_bytes(tag, n, p) for tag, n, p in chunks)


def _read_all(data: bytes) -> None:
    t = Trace.from_bytes(data)
    for _ in t.events():
        pass


def _replace(data: bytes, tag: bytes, payload: bytes, which: int = 0) -> bytes:
    head, chunks = _split(data)
    hits = [c for c in chunks if c[0] == tag]
    hits[which][2] = payload
    return _join(head, chunks)


def _z(obj) -> bytes:
    return zlib.compress(json.dumps(obj).encode())


def _zm(obj) -> bytes:
    return zlib.compress(marshal.dumps(obj, 4))


def test_the_unedited_trace_reads(data):
    _read_all(data)
    assert b"EVTF" in data and b"TABL" in data  # the cases below edit real chunks


@pytest.mark.parametrize("tag, payload", [
    (b"TABL", _z([1, 2, 3])), (b"TABL", _z("tables")), (b"TABL", _z({"strings": [1, 2]})),
    (b"TABL", _z({"tasks": [["t", "high", 0, 0, 0, "x", 1]]})),
    (b"TABL", _z({"tasks": [["t", 1, 0]]})), (b"TABL", _z({"tasks": "t"})),
    (b"TABL", _z({"objects": [["mutex"]]})), (b"TABL", _z({"objects": [[1, 2]]})),
    (b"TABL", _z({"object_names": [1]})), (b"TABL", zlib.compress(b"[" * 100_000)),
    (b"ENDT", _z([])), (b"ENDT", _z({"end_ns": "soon"})), (b"ENDT", _z({"words": 1.5})),
    (b"EVTF", _zm([(lambda: 1).__code__])), (b"EVTF", _zm({"a": 1})),
    (b"EVTF", _zm([1, 2, 3] * 50)), (b"EVTF", zlib.compress(b"\xe3" + bytes(40))),
    (b"EVTF", zlib.compress(marshal.dumps([{"a": 1}], 4)[:-2])),
    (b"EVTF", zlib.compress(marshal.dumps([{"a": 1}], 4) + b"N")),
    (b"EVTF", zlib.compress(b"[" + struct.pack("<i", -1))), (b"EVTF", b"not zlib"),
    (b"EVTS", zlib.compress(struct.pack("<3q", -5, 0, 0))),
    (b"EVTS", zlib.compress(struct.pack("<3q", 99, 0, 0))),
    (b"EVTS", zlib.compress(struct.pack("<2q", F.SWITCH, 0))),
    (b"EVTS", zlib.compress(struct.pack("<4q", F.EVENT, 0, 0, 10**9))),
])
def test_wrong_content_with_a_valid_crc_is_a_trace_error(data, tag, payload):
    with pytest.raises(TraceError):
        _read_all(_replace(data, tag, payload))


def test_a_code_object_is_refused_before_marshal_sees_it(data, monkeypatch):
    seen = []
    monkeypatch.setattr(F.marshal, "loads", lambda b: seen.append(b) or [])
    with pytest.raises(TraceError, match="code object"):
        _read_all(_replace(data, b"EVTF", _zm([{"f": (lambda: 1).__code__}])))
    assert not seen


def test_header_meta_must_be_an_object(data):
    head, chunks = _split(data)
    body = json.dumps({"format": "bugbot-emu trace", "version": F.VERSION, "meta": [1]}).encode()
    bad = F.MAGIC + struct.pack("<II", F.VERSION, len(body)) + body
    with pytest.raises(TraceError, match="header"):
        _read_all(_join(bad, chunks))


@pytest.mark.parametrize("value", [
    None, True, 0, -2**70, 2**100, 1.5, float("inf"), "text", "é" * 300, b"\x00\xff",
    (1, "a", (2.0,)), [1, [2, [3]]], {"k": {"n": [1]}}, {1, 2}, frozenset({"a"}),
    [{"a": ("x",) * 300}] * 3,
])
def test_check_marshal_accepts_every_data_type(value):
    F.check_marshal(marshal.dumps([value], 4))


def _fuzz_chunks(data_fixture_bytes: bytes, data: st.DataObject) -> None:
    head, chunks = _split(data_fixture_bytes)
    c = data.draw(st.sampled_from(chunks))
    raw = zlib.decompress(c[2]) if c[0] != b"EVTR" else c[2]
    edits = data.draw(st.lists(st.tuples(st.integers(0, max(0, len(raw) - 1)),
                                         st.integers(0, 255)), min_size=1, max_size=6))
    buf = bytearray(raw)
    for at, byte in edits:
        if buf:
            buf[at % len(buf)] = byte
    if data.draw(st.booleans()):
        buf = buf[:data.draw(st.integers(0, len(buf)))]
    c[2] = zlib.compress(bytes(buf)) if c[0] != b"EVTR" else bytes(buf)
    try:
        _read_all(_join(head, chunks))
    except TraceError:
        pass


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_fuzz_edited_chunks_with_valid_crcs(data_fixture_bytes, data):
    _fuzz_chunks(data_fixture_bytes, data)


@pytest.mark.slow
@settings(max_examples=5000, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_fuzz_edited_chunks_with_valid_crcs_in_depth(data_fixture_bytes, data):
    _fuzz_chunks(data_fixture_bytes, data)


@pytest.fixture(scope="module")
def data_fixture_bytes(data) -> bytes:
    return data


def _fuzz_analysis(data_fixture_bytes: bytes, data: st.DataObject) -> None:
    """Edited event words (valid CRCs, right types) analyse or give a TraceError: never an
    IndexError from a dangling id, never a window search as long as a damaged time."""
    from emu.trace import analyze
    head, chunks = _split(data_fixture_bytes)
    c = data.draw(st.sampled_from([c for c in chunks if c[0] == b"EVTS"]))
    buf = bytearray(zlib.decompress(c[2]))
    for at, byte in data.draw(st.lists(st.tuples(st.integers(0, len(buf) - 1),
                                                 st.integers(0, 255)), min_size=1, max_size=4)):
        buf[at] = byte
    c[2] = zlib.compress(bytes(buf))
    try:
        analyze(Trace.from_bytes(_join(head, chunks)))
    except TraceError:
        pass


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_fuzz_analysis_of_edited_events(data_fixture_bytes, data):
    _fuzz_analysis(data_fixture_bytes, data)
