"""Reading a ``.bbtrace`` back: its tables up front, its events streamed chunk by chunk."""

from __future__ import annotations

import io
import os
import shutil
import zlib
from collections.abc import Iterator
from typing import IO, Any, NamedTuple

from emu.trace import format as F

_SCALAR = frozenset((int, float, str, bool, type(None)))


def _normalize(fields: dict[str, Any]) -> dict[str, Any]:
    """Field values as JSON-able data: bytes as hex, tuples as lists, anything else as text."""
    out: dict[str, Any] = {}
    for k, v in fields.items():
        if type(v) in _SCALAR:
            out[k] = v
        elif isinstance(v, bytes):
            out[k] = v.hex()
        elif isinstance(v, (tuple, list)):
            out[k] = [x if type(x) in _SCALAR else str(x) for x in v]
        elif isinstance(v, (set, frozenset)):
            out[k] = sorted(str(x) for x in v)
        else:
            out[k] = str(v)
    return out


#: disk code -> builder of its logical record from the stored words (t first)
_EXPAND: dict[int, Any] = {
    F.STATE: lambda a: (F.STATE, a[0], a[1], F.BLOCKED, a[2], a[3]),
    F.W_READY: lambda a: (F.STATE, a[0], a[1], F.READY, -1, -1),
    F.W_SUSPENDED: lambda a: (F.STATE, a[0], a[1], F.SUSPENDED, -1, -1),
    F.W_DELETED: lambda a: (F.STATE, a[0], a[1], F.DELETED, -1, -1),
    F.API: lambda a: (F.API, a[0], a[1], a[2], a[3], 1, a[4]),
    F.W_API_FAIL: lambda a: (F.API, a[0], a[1], a[2], a[3], 0, a[4]),
    F.CRIT: lambda a: (F.CRIT, a[0], a[1], a[2], 1, a[3]),
    F.W_CRIT_EXIT: lambda a: (F.CRIT, a[0], a[1], a[2], 0, 0),
    F.ISR: lambda a: (F.ISR, a[0], a[1], a[2], 1),
    F.W_ISR_EXIT: lambda a: (F.ISR, a[0], a[1], a[2], 0),
}


#: logical record code -> positions of its task fields (kernel ids on disk, indices out)
_TASK_POS: dict[int, tuple[int, ...]] = {
    F.SWITCH: (3,), F.STATE: (2,), F.CREATE: (2, 3), F.DELETE: (2,), F.API: (2,),
    F.WAKE: (2, 4), F.PRIO: (2,)}


class TaskInfo(NamedTuple):
    """A task as first seen: name, priority at creation, affinity (-1 none), flags, boot, site
    and its kernel id in that boot."""

    name: str
    prio: int
    affinity: int
    flags: int
    boot: int
    site: str
    kid: int

    @property
    def is_idle(self) -> bool:
        return bool(self.flags & F.F_IDLE)

    @property
    def is_isr(self) -> bool:
        return bool(self.flags & F.F_ISR)


class ObjInfo(NamedTuple):
    """A kernel object: kind ("mutex", "queue", "portmux", "notify", ...) and name."""

    kind: str
    name: str


def _is_int(v: Any) -> bool:
    return type(v) is int


#: the TABL row layouts: (name, prio, affinity, flags, boot, site, id) and (kind, name)
_TASK_ROW = (str, int, int, int, int, str, int)
_OBJ_ROW = (str, str)


def _rows_ok(rows: Any, layout: tuple[type, ...]) -> bool:
    return isinstance(rows, list) and all(
        type(r) is list and len(r) == len(layout) and
        all(type(x) is t for x, t in zip(r, layout, strict=True)) for r in rows)


def _checked_table(tab: Any) -> dict[str, Any]:
    """A TABL payload whose every field has the type the format gives it (else TraceError)."""
    if not isinstance(tab, dict):
        raise F.TraceError(f"corrupt trace tables: a {type(tab).__name__}, not an object")
    for key, ok in (("strings", lambda v: isinstance(v, list) and
                     all(type(x) is str for x in v)),
                    ("tasks", lambda v: _rows_ok(v, _TASK_ROW)),
                    ("objects", lambda v: _rows_ok(v, _OBJ_ROW)),
                    ("object_names", lambda v: v is None or isinstance(v, list) and
                     all(type(x) is str for x in v))):
        if key in tab and not ok(tab[key]):
            raise F.TraceError(f"corrupt trace tables: {key!r} has the wrong types")
    return tab


def _unique(names: list[str]) -> list[str]:
    """Make display labels unique by appending ``#2``, ``#3``... to repeats."""
    seen: dict[str, int] = {}
    out = []
    for n in names:
        c = seen.get(n, 0) + 1
        seen[n] = c
        out.append(n if c == 1 else f"{n}#{c}")
    return out


class Trace:
    """A recorded run: ``strings``, ``tasks``, ``objects``, ``meta``, ``end_ns`` and
    :meth:`events` (a fresh pass over every record each call)."""

    def __init__(self, source: str | bytes, head: dict[str, Any], strings: list[str],
                 tasks: list[TaskInfo], objects: list[ObjInfo],
                 chunks: list[tuple[int, ...]], end: dict[str, Any]) -> None:
        self._source = source
        self.version: int = int(head.get("version", F.VERSION))
        self.meta: dict[str, Any] = head.get("meta", {})
        self.strings = strings
        self.tasks = tasks
        self.objects = objects
        self._chunks = chunks
        self.end_ns: int = int(end.get("end_ns", 0))
        self.n_words: int = int(end.get("words", 0))
        boots = [t.boot for t in tasks]
        self.task_labels = _unique([t.name if t.boot == 0 else f"{t.name}@boot{t.boot}"
                                    for t in tasks])
        self.boots = (max(boots) + 1) if boots else 1
        self.object_labels = _unique([o.name for o in objects])
        self._ids: dict[int, dict[int, int]] = {}  # boot -> kernel id -> table index
        for i, t in enumerate(tasks):
            self._ids.setdefault(t.boot, {})[t.kid] = i

    # ---------------------------------------------------------------- loading

    @classmethod
    def open(cls, path: str | os.PathLike) -> Trace:
        """Read a trace file's tables (events are read lazily by :meth:`events`)."""
        path = os.fspath(path)
        try:
            with open(path, "rb") as f:
                return cls._scan(path, f)
        except OSError as e:
            raise F.TraceError(f"cannot read trace {path}: {e.strerror or e}") from e

    @classmethod
    def from_bytes(cls, data: bytes) -> Trace:
        """A trace held in memory."""
        return cls._scan(bytes(data), io.BytesIO(data))

    @classmethod
    def _scan(cls, source: str | bytes, f: IO[bytes]) -> Trace:
        head = F.read_header(f)
        strings: list[str] = []
        tasks: list[TaskInfo] = []
        objects: list[ObjInfo] = []
        chunks: list[tuple[int, ...]] = []
        end: dict[str, Any] | None = None
        while True:
            ch = F.read_chunk_head(f)
            if ch is None:
                break
            tag, n, length, crc = ch
            if end is not None:
                raise F.TraceError("corrupt trace (data after the end marker)")
            if tag in (b"EVTS", b"EVTR"):
                chunks.append((f.tell(), length, crc, tag == b"EVTS", -1, 0, 0))
                f.seek(length, io.SEEK_CUR)
                continue
            if tag == b"EVTF":
                if not chunks or chunks[-1][4] >= 0:
                    raise F.TraceError("corrupt trace (event fields without their events)")
                chunks[-1] = chunks[-1][:4] + (f.tell(), length, crc)
                f.seek(length, io.SEEK_CUR)
                continue
            payload = F.read_payload(f, length, crc)
            if tag == b"TABL":
                tab = _checked_table(F.decode_json(payload))
                strings.extend(tab.get("strings", ()))
                tasks.extend(TaskInfo(*row) for row in tab.get("tasks", ()))
                objects.extend(ObjInfo(*row) for row in tab.get("objects", ()))
                names = tab.get("object_names")
                if names is not None:
                    if len(names) != len(objects):
                        raise F.TraceError("corrupt trace tables: object_names has "
                                           f"{len(names)} names for {len(objects)} objects")
                    objects = [ObjInfo(o.kind, nm) for o, nm in zip(objects, names,
                                                                       strict=True)]
            elif tag == b"ENDT":
                end = F.decode_json(payload)
                if not isinstance(end, dict) or not all(
                        _is_int(end.get(k, 0)) for k in ("end_ns", "words")):
                    raise F.TraceError("corrupt trace end marker")
            else:
                raise F.TraceError(f"corrupt trace (unknown chunk {tag!r})")
        if end is None:
            raise F.TraceError("truncated trace: no end marker (was the recorder closed?)")
        return cls(source, head, strings, tasks, objects, chunks, end)

    # ---------------------------------------------------------------- events

    def _payloads(self) -> Iterator[tuple[bytes, bool, bytes | None]]:
        """Per event chunk: (words payload, compressed?, fields payload or None)."""
        src = self._source
        if isinstance(src, bytes):
            mv = memoryview(src)

            def get(off: int, length: int, crc: int) -> bytes:
                p = bytes(mv[off:off + length])
                if zlib.crc32(p) != crc:
                    raise F.TraceError("corrupt trace (chunk checksum mismatch)")
                return p
            for off, length, crc, z, foff, flen, fcrc in self._chunks:
                yield get(off, length, crc), z, get(foff, flen, fcrc) if foff >= 0 else None
            return
        try:
            f = open(src, "rb")  # noqa: SIM115 - closed below, also when the caller stops early
        except OSError as e:
            raise F.TraceError(f"cannot read trace {src}: {e.strerror or e}") from e
        with f:
            for off, length, crc, z, foff, flen, fcrc in self._chunks:
                f.seek(off)
                words = F.read_payload(f, length, crc)
                fields = None
                if foff >= 0:
                    f.seek(foff)
                    fields = F.read_payload(f, flen, fcrc)
                yield words, z, fields

    def events(self) -> Iterator[tuple]:
        """Every record in order: ``(code, t_ns, *fields)`` as in :data:`format.RECORDS`;
        an EVENT is ``(EVENT, t_ns, actor, kind, fields_dict)``."""
        S = self.strings
        lengths = F.LENGTHS
        expand = _EXPAND
        task_pos = _TASK_POS
        EVENT, IO_WAIT, I2C, SIGNAL, RANGE = F.EVENT, F.W_IO_WAIT, F.W_I2C, F.W_SIGNAL, F.W_RANGE
        BLOCKED = F.W_BLOCKED
        i2c_keys = F.I2C_FIELDS
        ids = self._ids
        m: dict[int, int] = ids.get(0, {})
        for payload, z, fpayload in self._payloads():
            w = F.decode_words(payload, z).tolist()
            fields = F.decode_fields(fpayload) if fpayload is not None else []
            nf = 0
            i, n = 0, len(w)
            try:
                while i < n:
                    code = w[i]
                    if code == EVENT:
                        d = fields[nf]
                        if type(d) is not dict:
                            raise F.TraceError("corrupt trace (an event's fields are not a "
                                               "dict)")
                        for v in d.values():
                            if type(v) not in _SCALAR:
                                d = _normalize(d)
                                break
                        yield (EVENT, w[i + 1], m.get(w[i + 2], -1), S[w[i + 3]], d)
                        nf += 1
                        i += 4
                        continue
                    if code == BLOCKED:
                        t, task, r, o, core, nxt = w[i + 1:i + 7]
                        yield (F.STATE, t, m.get(task, -1), F.BLOCKED, r, o)
                        yield (F.SWITCH, t, core, m.get(nxt, -1))
                        i += 7
                        continue
                    if code == RANGE:
                        yield (EVENT, w[i + 1], m.get(w[i + 2], -1), "range",
                               {"name": S[w[i + 3]], "phase": "begin" if w[i + 4] else "end"})
                        i += 5
                        continue
                    if code == SIGNAL:
                        v = fields[nf]
                        if type(v) not in _SCALAR:
                            v = _normalize({"value": v})["value"]
                        yield (EVENT, w[i + 1], m.get(w[i + 2], -1), "signal",
                               {"name": S[w[i + 3]], "value": v})
                        nf += 1
                        i += 4
                        continue
                    if code == I2C:
                        t, a, b, addr, r, nb, start, dur, res = w[i + 1:i + 10]
                        yield (EVENT, t, m.get(a, -1), "i2c",
                               dict(zip(i2c_keys, (S[b], addr, S[r], nb, start, dur, S[res]),
                                        strict=True)))
                        i += 10
                        continue
                    if code == IO_WAIT:
                        t, task, r, o, core, idle, wake = w[i + 1:i + 8]
                        task, idle = m.get(task, -1), m.get(idle, -1)
                        yield (F.STATE, t, task, F.BLOCKED, r, o)
                        yield (F.SWITCH, t, core, idle)
                        yield (F.STATE, wake, task, F.READY, -1, -1)
                        yield (F.SWITCH, wake, core, task)
                        i += 8
                        continue
                    if code < 0:
                        raise IndexError(code)
                    size = lengths[code] + 2
                    x = expand.get(code)
                    ev = tuple(w[i:i + size]) if x is None else x(w[i + 1:i + size])
                    i += size
                    pos = task_pos.get(ev[0])
                    if pos is not None:
                        ev = list(ev)
                        for p in pos:
                            ev[p] = m.get(ev[p], -1)
                        ev = tuple(ev)
                    elif code == F.START:
                        m = ids.get(ev[2], {})
                    yield ev
            except (IndexError, TypeError, KeyError, ValueError, AttributeError) as e:
                raise F.TraceError("corrupt trace (an unknown record code, a record that runs "
                                   "past its chunk, or an unknown string)") from e

    # ---------------------------------------------------------------- helpers

    def save(self, path: str | os.PathLike) -> str:
        """Write this trace as a ``.bbtrace`` file (a copy of the recorded bytes)."""
        path = os.fspath(path)
        src = self._source
        if isinstance(src, bytes):
            with open(path, "wb") as f:
                f.write(src)
        elif os.path.abspath(src) != os.path.abspath(path):
            shutil.copyfile(src, path)
        return path

    def s(self, i: int) -> str | None:
        """String ``i`` of the string table (None for -1)."""
        return self.strings[i] if i >= 0 else None

    def task_label(self, i: int) -> str:
        """A task's unique display label ("kernel" for -1)."""
        return self.task_labels[i] if i >= 0 else "kernel"

    def object_label(self, i: int) -> str:
        """An object's unique display label ("-" for -1)."""
        return self.object_labels[i] if i >= 0 else "-"


def load(path: str | os.PathLike) -> Trace:
    """Open a ``.bbtrace`` file (raises :class:`~emu.trace.format.TraceError` if unreadable)."""
    return Trace.open(path)
