"""The ``.bbtrace`` file format: record codes, word layouts and the chunked container.

A trace is a stream of int64 words written in chunks so that a long run never holds more than
one chunk in memory. Layout (all integers little-endian)::

    file   := MAGIC u32:version u32:len header[len] chunk*
    header := JSON object (UTF-8, sorted keys): {"format", "version", "meta": {...}}
    chunk  := tag[4] u32:n u32:len u32:crc32(payload) payload[len]

    tag "TABL": zlib(JSON) of the table rows new since the previous TABL (n = 0):
                {"strings": [...],
                 "tasks": [[name, prio, affinity, flags, boot, site, id], ...],
                 "objects": [[kind, name], ...], "object_names": [...]}
    tag "EVTS": zlib(int64 words), n = number of words ("EVTR": the same, uncompressed)
    tag "EVTF": zlib(marshal version 4 of the list of EVENT field dicts (and W_SIGNAL
                values) of the EVTS chunk just before it), n = number of items
    tag "ENDT": zlib(JSON) {"end_ns", "words"}; the last chunk

A TABL always precedes the EVTS chunks that use its rows; the final TABL carries
"object_names" (every object's name at the end, after any vQueueAddToRegistry). Records name a
task by its kernel id (ISR pseudo-tasks: -1 - core; :data:`NO_TASK` for kernel context), which
the task table maps, per boot (START records), to the task; readers yield table indices.
Strings and objects are numbered in order of first appearance (-1 = none), so the bytes depend
only on the run (marshal's back-references follow object sharing, which the program
determines). Field values are kept when they are numbers, strings, bools, None, bytes, tuples
or lists; other objects are stored as text (``name`` if they have one).

Each record in EVTS is ``code, t_ns`` followed by the words :data:`DISK` gives for the code;
readers expand them into the records of :data:`RECORDS` (the common variants are stored
shorter: a "ready" state has no reason or object, an API call's success is in its code, an
exit has no spin time; a WAKE implies its task's "ready"). An ``EVENT`` takes the next dict of
its EVTF chunk as its fields. Every payload is covered by its
CRC, checked before it is decoded, and readers check the types of what they decode: a damaged
or crafted chunk is a :class:`TraceError`, and an EVTF is walked (:func:`check_marshal`) before
marshal loads it, so only data, never code, is unmarshalled.
"""

from __future__ import annotations

import json
import marshal
import struct
import sys
import zlib
from array import array
from typing import IO, Any

MAGIC = b"BBTRACE\n"
VERSION = 2
#: versions this reader reads (version 1 is version 2 without the W_IO_WAIT .. W_BLOCKED
#: records)
READABLE_VERSIONS = (1, 2)
NONE = -(1 << 63)  # an absent integer value
NO_TASK = -(1 << 40)  # "no task" (kernel context) where a record names a task
INT_MIN, INT_MAX = -(1 << 63) + 1, (1 << 63) - 1

# record codes
START, END, SWITCH, STATE, CREATE, DELETE, API, WAKE, CRIT, ISR, EVENT, FINDING, PRIO = range(13)

#: code -> (name, fields after ``code, t_ns``)
RECORDS: dict[int, tuple[str, tuple[str, ...]]] = {
    START: ("start", ("boot",)),  # followed by a SWITCH per core to what it runs
    END: ("end", ()),
    SWITCH: ("switch", ("core", "next")),  # the previous task is the core's last SWITCH
    STATE: ("state", ("task", "state", "reason", "obj")),
    CREATE: ("create", ("task", "parent")),
    DELETE: ("delete", ("task",)),
    API: ("api", ("actor", "op", "obj", "ok", "value")),
    WAKE: ("wake", ("waker", "obj", "task")),  # the task is ready from now (no STATE follows)
    CRIT: ("crit", ("core", "mux", "enter", "spin_ns")),
    ISR: ("isr", ("core", "name", "enter")),
    EVENT: ("event", ("actor", "kind")),  # its fields: the next dict of the EVTF chunk
    FINDING: ("finding", ("kind", "message", "task", "core", "severity")),
    PRIO: ("prio", ("task", "prio")),
}

# task states as recorded (RUNNING and NEW are derived by readers)
READY, BLOCKED, SUSPENDED, DELETED, RUNNING, NEW = range(6)

# on-disk variants (codes 0..12 are stored as in RECORDS except STATE, API, CRIT and ISR,
# which on disk mean: blocked, succeeded, enter, enter); W_IO_WAIT stands for four records:
# the task blocked and the core switched to its idle task at t_ns, then the reverse at wake_ns
# W_I2C is an EVENT of kind "i2c" with its fields in the words (strings interned), and
# W_SIGNAL one of kind "signal": its name in the words, its value the next item of the EVTF
# list; W_RANGE one of kind "range" with no arguments (phase: 1 begin, 0 end); W_BLOCKED
# stands for the task's "blocked" state and its core's switch to the next task
W_READY, W_SUSPENDED, W_DELETED, W_API_FAIL, W_CRIT_EXIT, W_ISR_EXIT, W_IO_WAIT, W_I2C, \
    W_SIGNAL, W_RANGE, W_BLOCKED = range(13, 24)
#: the fields of an "i2c" EVENT, in order (W_I2C stores them after the actor)
I2C_FIELDS: tuple[str, ...] = ("bus", "addr", "rw", "nbytes", "start_ns", "dur_ns", "result")
#: disk code -> (stored words after ``code, t_ns``, the logical record it expands to)
DISK: dict[int, tuple[tuple[str, ...], str]] = {
    **{c: (f, n) for c, (n, f) in RECORDS.items()},
    STATE: (("task", "reason", "obj"), "state blocked"),
    API: (("actor", "op", "obj", "value"), "api ok=1"),
    CRIT: (("core", "mux", "spin_ns"), "crit enter=1"),
    ISR: (("core", "name"), "isr enter=1"),
    W_READY: (("task",), "state ready"),
    W_SUSPENDED: (("task",), "state suspended"),
    W_DELETED: (("task",), "state deleted"),
    W_API_FAIL: (("actor", "op", "obj", "value"), "api ok=0"),
    W_CRIT_EXIT: (("core", "mux"), "crit enter=0 spin_ns=0"),
    W_ISR_EXIT: (("core", "name"), "isr enter=0"),
    W_IO_WAIT: (("task", "reason", "obj", "core", "idle", "wake_ns"),
                "state blocked, switch to idle; at wake_ns: state ready, switch back"),
    W_I2C: (("actor", *I2C_FIELDS), 'event kind="i2c" with these fields'),
    W_SIGNAL: (("actor", "name"), 'event kind="signal" {name, value: the next EVTF item}'),
    W_RANGE: (("actor", "name", "begin"), 'event kind="range" {name, phase}'),
    W_BLOCKED: (("task", "reason", "obj", "core", "next"), "state blocked, then switch"),
}
#: number of stored words after ``code, t_ns``, per disk code
LENGTHS: tuple[int, ...] = tuple(len(DISK[c][0]) for c in range(len(DISK)))
#: how the recorder stores a task_state: state name -> disk code
STATE_DISK: dict[str, int] = {"ready": W_READY, "blocked": STATE, "suspended": W_SUSPENDED,
                              "deleted": W_DELETED}
STATE_NAMES: tuple[str, ...] = ("ready", "blocked", "suspended", "deleted", "running", "new")

# task flags
F_IDLE, F_ISR = 1, 2

#: types an EVENT field value keeps as it is in the trace (readers turn bytes into hex and
#: tuples into lists); others are stored as text
FIELD_TYPES: tuple[type, ...] = (int, float, str, bool, type(None), bytes, tuple)

_CHUNK = struct.Struct("<4sIII")
_U32X2 = struct.Struct("<II")
_BIG = sys.byteorder == "big"


class TraceError(Exception):
    """A trace file that cannot be read: not a trace, a newer version, truncated or corrupt."""


def header_bytes(meta: dict[str, Any]) -> bytes:
    """The file's magic, version and JSON header."""
    body = json.dumps({"format": "bugbot-emu trace", "version": VERSION, "meta": meta},
                      sort_keys=True, separators=(",", ":"), default=str).encode()
    return MAGIC + _U32X2.pack(VERSION, len(body)) + body


def chunk_bytes(tag: bytes, n: int, payload: bytes) -> bytes:
    """One chunk: tag, count, length, CRC and payload."""
    return _CHUNK.pack(tag, n, len(payload), zlib.crc32(payload)) + payload


def words_bytes(words: list[int]) -> bytes:
    """A list of int64 words as little-endian bytes (an EVTS payload before compression)."""
    return struct.pack(f"<{len(words)}q", *words)


MARSHAL_VERSION = 4


def fields_bytes(dicts: list[dict[str, Any]]) -> bytes:
    """A list of field dicts as an EVTF payload before compression (marshal: C speed, binary
    floats, and loading runs no code)."""
    return marshal.dumps(dicts, MARSHAL_VERSION)


def decode_fields(payload: bytes) -> list[dict[str, Any]]:
    """Decompress an EVTF payload back into its list of field dicts.

    The marshal bytes are checked first (:func:`check_marshal`): only data types, never a code
    object, so even a crafted file with a valid CRC unmarshals nothing but data.
    """
    try:
        raw = zlib.decompress(payload)
    except zlib.error as e:
        raise TraceError(f"corrupt event fields chunk: {e}") from e
    check_marshal(raw)
    try:
        out = marshal.loads(raw)
    except (ValueError, EOFError, TypeError) as e:
        raise TraceError(f"corrupt event fields chunk: {e}") from e
    if not isinstance(out, list):
        raise TraceError("corrupt event fields chunk (not a list)")
    return out


#: marshal type codes (Python/marshal.c) a field list may hold: no code objects, nothing that
#: runs or imports anything
_M_FIXED = {ord("N"): 0, ord("F"): 0, ord("T"): 0, ord("i"): 4, ord("g"): 8, ord("r"): 4}
_M_SIZED = frozenset(map(ord, "stuaA"))  # int32 length, then that many bytes
_M_SHORT = frozenset(map(ord, "zZ"))  # one length byte
_M_SEQ = frozenset(map(ord, "([<>"))  # int32 count, then the items
_M_DEPTH = 64
_I32 = struct.Struct("<i")


def check_marshal(data: bytes) -> None:
    """Walk a marshal (version 4) stream without building it; TraceError unless it is one
    object made only of None, bools, ints, floats, str, bytes, tuples, lists, sets and dicts."""
    n, i = len(data), 0
    stack: list[int | None] = []  # items left per open container; None: a dict (ends at '0')
    try:
        while True:
            code = data[i] & 0x7F
            i += 1
            if code == 0x30 and stack and stack[-1] is None:  # NULL: the end of a dict
                stack.pop()
            elif code in _M_FIXED:
                i += _M_FIXED[code]
            elif code in _M_SIZED:
                size = _I32.unpack_from(data, i)[0]
                i += 4 + size
                if size < 0:
                    raise TraceError("corrupt event fields chunk (negative length)")
            elif code in _M_SHORT:
                i += 1 + data[i]
            elif code == ord("l"):
                i += 4 + 2 * abs(_I32.unpack_from(data, i)[0])
            elif code in _M_SEQ or code == ord(")") or code == ord("{"):
                if code == ord("{"):
                    count: int | None = None
                elif code == ord(")"):
                    count, i = data[i], i + 1
                else:
                    count, i = _I32.unpack_from(data, i)[0], i + 4
                    if count < 0:
                        raise TraceError("corrupt event fields chunk (negative count)")
                if count != 0:
                    if len(stack) >= _M_DEPTH:
                        raise TraceError("corrupt event fields chunk (nested too deeply)")
                    stack.append(count)
                    continue
            else:
                what = "a code object" if code == ord("c") else f"marshal type {code:#04x}"
                raise TraceError(f"corrupt event fields chunk ({what} where only data may be)")
            if i > n:
                raise IndexError
            while stack and stack[-1] is not None:  # one item done: close full containers
                left = stack[-1] - 1  # type: ignore[operator]
                if left:
                    stack[-1] = left
                    break
                stack.pop()
            if not stack:
                break
    except (IndexError, struct.error):
        raise TraceError("corrupt event fields chunk (truncated)") from None
    if i != n:
        raise TraceError("corrupt event fields chunk (data after the field list)")


def json_bytes(obj: Any) -> bytes:
    """A TABL/ENDT payload before compression (deterministic: fixed separators)."""
    return json.dumps(obj, separators=(",", ":"), ensure_ascii=False).encode()


def decode_words(payload: bytes, compressed: bool = True) -> array:
    """Decompress an EVTS payload back into int64 words."""
    a = array("q")
    try:
        a.frombytes(zlib.decompress(payload) if compressed else payload)
    except (zlib.error, ValueError) as e:
        raise TraceError(f"corrupt event chunk: {e}") from e
    if _BIG:
        a.byteswap()
    return a


def decode_json(payload: bytes) -> Any:
    """Decompress and parse a TABL or ENDT payload."""
    try:
        return json.loads(zlib.decompress(payload).decode())
    except (zlib.error, ValueError, UnicodeDecodeError) as e:
        raise TraceError(f"corrupt table chunk: {e}") from e
    except RecursionError:
        raise TraceError("corrupt table chunk (nested too deeply)") from None


def read_header(f: IO[bytes]) -> dict[str, Any]:
    """Read and check the magic, version and header; leaves ``f`` at the first chunk."""
    magic = f.read(len(MAGIC))
    if magic != MAGIC:
        raise TraceError("not a bugbot-emu trace (bad magic)")
    raw = f.read(_U32X2.size)
    if len(raw) != _U32X2.size:
        raise TraceError("truncated trace header")
    version, n = _U32X2.unpack(raw)
    if version not in READABLE_VERSIONS:
        raise TraceError(f"trace format version {version} is not supported (this reader: "
                         f"{', '.join(map(str, READABLE_VERSIONS))})")
    body = f.read(n)
    if len(body) != n:
        raise TraceError("truncated trace header")
    try:
        head = json.loads(body.decode())
    except (ValueError, UnicodeDecodeError) as e:
        raise TraceError(f"corrupt trace header: {e}") from e
    except RecursionError:
        raise TraceError("corrupt trace header (nested too deeply)") from None
    if not isinstance(head, dict) or head.get("version") != version or \
            not isinstance(head.get("meta", {}), dict):
        raise TraceError("corrupt trace header")
    return head


def read_chunk_head(f: IO[bytes]) -> tuple[bytes, int, int, int] | None:
    """The next chunk's (tag, n, length, crc), or None at the end of the file."""
    raw = f.read(_CHUNK.size)
    if not raw:
        return None
    if len(raw) != _CHUNK.size:
        raise TraceError("truncated trace (partial chunk header)")
    return _CHUNK.unpack(raw)


def read_payload(f: IO[bytes], length: int, crc: int) -> bytes:
    """Read a chunk payload and check its CRC."""
    payload = f.read(length)
    if len(payload) != length:
        raise TraceError("truncated trace (partial chunk)")
    if zlib.crc32(payload) != crc:
        raise TraceError("corrupt trace (chunk checksum mismatch)")
    return payload
