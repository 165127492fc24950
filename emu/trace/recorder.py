"""The trace recorder: a kernel Monitor that packs every event into int64 words, chunk by chunk.

Attach it with ``Kernel(monitors=[rec])``. Records name a task by its kernel id (the task table
maps boot and id to the task); kernel objects and strings are interned to small integers in
order of first appearance; each event costs a dict lookup or two and one list extend, which
the kernel does itself for the hottest events (``emu.hooks.INLINE``; ``inline=False`` takes
them through the hook methods below instead, with the same bytes). Every
``chunk_words`` words the buffer is compressed and written to the file (or kept compressed in
memory), so a long run holds at most one raw chunk.
"""

from __future__ import annotations

import io
import os
import struct
from collections.abc import Callable
from typing import IO, Any

from emu.hooks import INLINE, Monitor
from emu.kernel import NS_PER_TICK, Task
from emu.trace import format as F
from emu.trace.reader import Trace
from emu.trace.sink import ChunkSink

_SWITCH, _API, _WAKE, _CRIT, _ISR = F.SWITCH, F.API, F.WAKE, F.CRIT, F.ISR
_EVENT, _CREATE, _DELETE, _PRIO = F.EVENT, F.CREATE, F.DELETE, F.PRIO
_STATE_DISK = F.STATE_DISK
_BLOCKED_W = F.STATE
_API_FAIL, _CRIT_EXIT, _ISR_EXIT = F.W_API_FAIL, F.W_CRIT_EXIT, F.W_ISR_EXIT
_NONE, _NO_TASK, _IO_WAIT, _I2C, _SIGNAL, _RANGE, _BLOCKED_SW = (
    F.NONE, F.NO_TASK, F.W_IO_WAIT, F.W_I2C, F.W_SIGNAL, F.W_RANGE, F.W_BLOCKED)
_SCALAR = frozenset((int, float, str, bool, type(None)))


def _safe_text(v: Any) -> str:
    """A deterministic text for an arbitrary field value (no memory addresses)."""
    name = getattr(v, "name", None)
    if isinstance(name, str):
        return name
    if isinstance(v, (bytes, bytearray, memoryview)):
        return bytes(v).hex()
    s = str(v)
    return type(v).__name__ if " at 0x" in s else s


class Recorder(Monitor):
    """Records a run into a ``.bbtrace`` stream; ``close()`` returns the :class:`Trace`.

    ``path``: stream to this file (else kept compressed in memory); ``meta``: JSON-able run
    description stored in the header (the seed is added at the start of the run);
    ``chunk_words``: words per chunk; ``level``: zlib level (0: store); ``threaded``: compress
    and write on a worker thread; ``inline``: let the kernel write the words of its hottest
    events itself (:data:`emu.hooks.INLINE`) instead of calling these hook methods (the bytes
    are the same either way; a subclass that overrides one of those methods is always called).
    """

    def __init__(self, path: str | os.PathLike | None = None, *,
                 meta: dict[str, Any] | None = None, chunk_words: int = 1 << 15,
                 level: int = 1, threaded: bool = True, inline: bool = True) -> None:
        self.path = os.fspath(path) if path is not None else None
        #: the kernel writes the INLINE hooks' words into ``_buf`` itself (see Kernel._rec)
        self.records_inline = inline and all(
            getattr(type(self), name) is getattr(Recorder, name) for name in INLINE)
        self.meta = dict(meta or {})
        self._limit = max(64, int(chunk_words))
        self._level = level
        self._out: IO[bytes] | None = None
        self._sink: ChunkSink | None = None
        self.threaded = threaded
        self._buf: list[int] = []
        self._tasks: dict[Any, int] = {}
        self._prio: list[int] = []
        self._new_tasks: list[list[Any]] = []
        self._objs: dict[Any, int] = {}
        self._obj_refs: list[Any] = []
        self._new_objs: list[int] = []
        self._strs: dict[str, int] = {}
        self._new_strs: list[str] = []
        self._oget = self._objs.get
        self._sget = self._strs.get
        self._fields: list[dict[str, Any]] = []
        self._boot = 0
        self._kernel: Any = None
        self._last_t = 0
        self.n_words = 0
        self.closed = False
        self._trace: Trace | None = None

    # ---------------------------------------------------------------- interning

    def _task(self, t: Any) -> int:
        """The word for task ``t`` in records: its kernel id (registering it on first sight)."""
        if t is None:
            return _NO_TASK
        if t not in self._tasks:
            self._tasks[t] = len(self._tasks)
            flags = (F.F_IDLE if t.is_idle else 0) | (F.F_ISR if t.is_isr else 0)
            aff = t.affinity if t.affinity is not None else -1
            self._new_tasks.append([t.name, t.prio, aff, flags, self._boot, t.site or "",
                                    t.id])
            if t.id >= 0:
                pr = self._prio
                while len(pr) <= t.id:
                    pr.append(-1)
                pr[t.id] = t.prio  # its priority at creation is in the table
        return t.id

    def _register_all(self) -> None:
        """Register every task of the running boot (a safety net for a late attach)."""
        k = self._kernel
        if k is None:
            return
        tasks = self._tasks
        for t in k.tasks:
            if t not in tasks:
                self._task(t)
        for c in k.cores:
            if c.isr_actor not in tasks:
                self._task(c.isr_actor)

    def _obj(self, o: Any) -> int:
        """The id of kernel object ``o``; a task as object means its notification slot."""
        if o is None:
            return -1
        task = None
        if o.__class__ is Task:
            task, o = o, ("notify", o)
        try:
            i = self._objs.get(o)
            key = o
        except TypeError:  # unhashable: by identity (the reference keeps the id unique)
            key = ("id", id(o))
            i = self._objs.get(key)
        if i is None:
            i = len(self._obj_refs)
            self._objs[key] = i
            self._obj_refs.append(o)
            self._new_objs.append(i)
        if task is not None:
            self._objs[task] = i  # the notify api names the task itself
        return i

    def _wait_ids(self, reason: str | None, obj: Any) -> tuple[int, int]:
        """The ids of a wait's reason and object (-1: none), as BLOCKED and IO_WAIT store."""
        r = -1 if reason is None else self._sget(reason)
        if r is None:
            r = self._str(reason)
        if obj is None:
            return r, -1
        try:
            o = self._oget(obj)
        except TypeError:
            o = None
        return r, self._obj(obj) if o is None else o

    def _str(self, s: str | None) -> int:
        if s is None:
            return -1
        i = self._strs.get(s)
        if i is None:
            i = len(self._strs)
            self._strs[s] = i
            self._new_strs.append(s)
        return i

    @staticmethod
    def _obj_row(o: Any) -> tuple[str, str | None]:
        """(kind, name) of an object; name None when it has none of its own."""
        if isinstance(o, tuple) and len(o) == 2 and o[0] == "notify" and o[1].__class__ is Task:
            return "notify", f"notify {o[1].name}"
        if isinstance(o, str):
            return "object", o
        kind = getattr(o, "kind", None)
        if not isinstance(kind, str):
            kind = type(o).__name__.lower()
        name = getattr(o, "name", None)
        return kind, name if isinstance(name, str) else None

    def _row(self, i: int) -> list[str]:
        kind, name = self._obj_row(self._obj_refs[i])
        return [kind, name if name is not None else f"{kind}#{i}"]

    # ---------------------------------------------------------------- output

    def _open(self) -> ChunkSink:
        if self.path is not None:
            out: IO[bytes] = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        else:
            out = io.BytesIO()
        out.write(F.header_bytes(self.meta))
        self._out = out
        self._sink = ChunkSink(out, threaded=self.threaded)
        return self._sink

    def _tables(self, final: bool = False) -> dict[str, Any] | None:
        if not (self._new_strs or self._new_tasks or self._new_objs or final):
            return None
        tab: dict[str, Any] = {"strings": self._new_strs, "tasks": self._new_tasks,
                               "objects": [self._row(i) for i in self._new_objs]}
        if final:
            tab["object_names"] = [self._row(i)[1] for i in range(len(self._obj_refs))]
        self._new_strs, self._new_tasks, self._new_objs = [], [], []
        return tab

    def _flush(self) -> None:
        """Hand the pending tables, the buffered words and their event fields to the sink."""
        sink = self._sink or self._open()
        level = self._level
        self._register_all()
        tab = self._tables()
        if tab is not None:
            sink.put(b"TABL", 0, F.json_bytes(tab), 6)
        buf = self._buf
        if not buf:
            return
        try:
            raw = F.words_bytes(buf)
        except struct.error:  # an out-of-range value (hot paths do not check): as NONE
            buf = [w if F.INT_MIN <= w <= F.INT_MAX else F.NONE for w in buf]
            raw = F.words_bytes(buf)
        sink.put(b"EVTS" if level else b"EVTR", len(buf), raw, level)
        fields = self._fields
        if fields:
            try:
                fraw = F.fields_bytes(fields)
            except ValueError:  # a value marshal cannot store (a Task, an object): as text
                fraw = F.fields_bytes([self._clean(d) if isinstance(d, dict)
                                       else self._clean({"value": d})["value"] for d in fields])
            sink.put(b"EVTF", len(fields), fraw, max(level, 1))
            self._fields = []
        self.n_words += len(buf)
        self._buf = []  # (an inline-recording kernel reads rec._buf afresh at each record)

    # ---------------------------------------------------------------- Monitor
    # Hot paths inline the interning lookups: a recorded event is one list extend. The kernel
    # writes the same words itself for the INLINE hooks of an inline recorder (emu.kernel):
    # a change to one of those methods must be made there too (tests compare the two).

    def on_start(self, kernel: Any) -> None:
        self._kernel = kernel
        self._boot = kernel.boot_count
        self._prio = []  # task ids restart at each boot
        self._register_all()
        if "seed" not in self.meta:
            self.meta["seed"] = kernel.seed
            self.meta.setdefault("ns_per_tick", NS_PER_TICK)
        t = kernel.now_ns
        self._last_t = max(self._last_t, t)
        self._buf += (F.START, t, kernel.boot_count)
        for c in kernel.cores:
            self._buf += (_SWITCH, t, c.id, self._task(c.current))

    def on_end(self, kernel: Any) -> None:
        self._last_t = max(self._last_t, kernel.now_ns)
        self._buf += (F.END, kernel.now_ns)
        self._flush()

    def task_create(self, t_ns: int, task: Any, parent: Any) -> None:
        self._buf += (_CREATE, t_ns, self._task(task), self._task(parent))

    def task_delete(self, t_ns: int, task: Any) -> None:
        self._buf += (_DELETE, t_ns, self._task(task))

    def switch(self, t_ns: int, core: int, prev: Any, nxt: Any) -> None:
        b = nxt.id  # prev is implied: what the core ran since its last SWITCH
        try:
            known = self._prio[b] == nxt.prio
        except IndexError:
            known = False
        if not known:
            self._prio_changed(t_ns, nxt)
        buf = self._buf
        buf += (_SWITCH, t_ns, core, b)
        if len(buf) >= self._limit:
            self._flush()

    def _prio_changed(self, t_ns: int, task: Any) -> None:
        """Record the priority ``task`` runs at (inheritance, vTaskPrioritySet)."""
        self._task(task)
        pr = self._prio
        while len(pr) <= task.id:
            pr.append(-1)
        pr[task.id] = task.prio
        self._buf += (_PRIO, t_ns, task.id, task.prio)

    def task_state(self, t_ns: int, task: Any, state: str, reason: str | None,
                   obj: Any) -> None:
        a = task.id
        code = _STATE_DISK[state]
        buf = self._buf
        if code != _BLOCKED_W:
            buf += (code, t_ns, a)
            return
        r, o = self._wait_ids(reason, obj)
        buf += (_BLOCKED_W, t_ns, a, r, o)
        if len(buf) >= self._limit:
            self._flush()

    def blocked(self, t_ns: int, task: Any, reason: str, obj: Any, core: int, nxt: Any) -> None:
        b = nxt.id
        try:
            known = self._prio[b] == nxt.prio
        except IndexError:
            known = False
        if not known:
            Monitor.blocked(self, t_ns, task, reason, obj, core, nxt)  # the switch notes it
            return
        r, o = self._wait_ids(reason, obj)
        buf = self._buf
        buf += (_BLOCKED_SW, t_ns, task.id, r, o, core, b)
        if len(buf) >= self._limit:
            self._flush()

    def io_wait(self, t_ns: int, wake_ns: int, core: int, task: Any, idle: Any, reason: str,
                obj: Any) -> None:
        a = task.id
        try:
            known = self._prio[a] == task.prio
        except IndexError:
            known = False
        if not known:
            Monitor.io_wait(self, t_ns, wake_ns, core, task, idle, reason, obj)
            return
        r, o = self._wait_ids(reason, obj)
        buf = self._buf
        buf += (_IO_WAIT, t_ns, a, r, o, core, idle.id, wake_ns)
        if len(buf) >= self._limit:
            self._flush()

    def api(self, t_ns: int, actor: Any, op: str, obj: Any, ok: bool, value: Any) -> None:
        a = _NO_TASK if actor is None else actor.id
        p = self._sget(op)
        if p is None:
            p = self._str(op)
        try:
            o = self._oget(obj)
        except TypeError:
            o = None
        if o is None:
            o = self._obj(obj)
        if value.__class__ is not int:  # counts, depths and masks; None for "no value"
            value = int(value) if isinstance(value, int) else _NONE
        buf = self._buf
        buf += (_API if ok else _API_FAIL, t_ns, a, p, o, value)
        if len(buf) >= self._limit:
            self._flush()

    def woken(self, t_ns: int, waker: Any, obj: Any, task: Any) -> None:
        # the WAKE record implies the task's "ready" (no STATE record follows it)
        a = _NO_TASK if waker is None else waker.id
        b = task.id
        try:
            o = self._oget(obj)
        except TypeError:
            o = None
        if o is None:
            o = self._obj(obj)
        buf = self._buf
        buf += (_WAKE, t_ns, a, o, b)

    def crit(self, t_ns: int, core: int, mux: Any, enter: bool, spin_ns: int) -> None:
        o = self._oget(mux)
        if o is None:
            o = self._obj(mux)
        buf = self._buf
        if enter:
            buf += (_CRIT, t_ns, core, o, spin_ns)
        else:
            buf += (_CRIT_EXIT, t_ns, core, o)
        if len(buf) >= self._limit:
            self._flush()

    def isr(self, t_ns: int, core: int, name: str, enter: bool) -> None:
        n = self._sget(name)
        if n is None:
            n = self._str(name)
        buf = self._buf
        buf += (_ISR if enter else _ISR_EXIT, t_ns, core, n)
        if len(buf) >= self._limit:
            self._flush()

    def event(self, t_ns: int, actor: Any, kind: str, fields: dict[str, Any]) -> None:
        # The kernel builds a fresh ``fields`` dict per event: keep it, encode it at the flush
        # (so a field value is read then: pass immutable values or copies, as devices do).
        a = _NO_TASK if actor is None else actor.id
        k = self._sget(kind)
        if k is None:
            k = self._str(kind)
        self._fields.append(fields)
        buf = self._buf
        buf += (_EVENT, t_ns, a, k)
        if len(buf) >= self._limit:
            self._flush()

    def i2c(self, t_ns: int, actor: Any, bus: str, addr: int, rw: str, nbytes: int,
            start_ns: int, dur_ns: int, result: str) -> None:
        sget = self._sget
        b, r, res = sget(bus), sget(rw), sget(result)
        if b is None or r is None or res is None:
            b, r, res = self._str(bus), self._str(rw), self._str(result)
        buf = self._buf
        buf += (_I2C, t_ns, _NO_TASK if actor is None else actor.id, b, addr, r, nbytes,
                start_ns, dur_ns, res)
        if len(buf) >= self._limit:
            self._flush()

    def signal(self, t_ns: int, actor: Any, name: str, value: Any) -> None:
        n = self._sget(name)
        if n is None:
            n = self._str(name)
        self._fields.append(value)
        buf = self._buf
        buf += (_SIGNAL, t_ns, _NO_TASK if actor is None else actor.id, n)
        if len(buf) >= self._limit:
            self._flush()

    def range(self, t_ns: int, actor: Any, name: str, begin: bool) -> None:
        n = self._sget(name)
        if n is None:
            n = self._str(name)
        buf = self._buf
        buf += (_RANGE, t_ns, _NO_TASK if actor is None else actor.id, n, 1 if begin else 0)
        if len(buf) >= self._limit:
            self._flush()

    @staticmethod
    def _clean(fields: dict[str, Any]) -> dict[str, Any]:
        """A field dict whose values marshal stores by value (tasks by name, objects as text)."""
        out: dict[str, Any] = {}
        for key, v in fields.items():
            if type(v) in _SCALAR:
                out[str(key)] = v
            elif isinstance(v, bool):
                out[str(key)] = bool(v)
            elif isinstance(v, (int, float, str)):  # subclasses (IntEnum...) as the base type
                out[str(key)] = int(v) if isinstance(v, int) else (
                    float(v) if isinstance(v, float) else str(v))
            elif isinstance(v, (bytes, bytearray, memoryview)):
                out[str(key)] = bytes(v)
            elif isinstance(v, tuple) and all(type(x) in _SCALAR for x in v):
                out[str(key)] = v
            else:
                out[str(key)] = _safe_text(v)
        return out

    def finding(self, finding: Any) -> None:
        core = finding.core if isinstance(finding.core, int) else -1
        self._buf += (F.FINDING, finding.time_ns, self._str(finding.kind),
                      self._str(finding.message), self._str(finding.task), core,
                      self._str(finding.severity))

    # ---------------------------------------------------------------- results

    def close(self) -> Trace:
        """Finish the stream (tables, end marker) and return the recorded :class:`Trace`."""
        if self._trace is not None:
            return self._trace
        self._flush()
        sink = self._sink or self._open()
        sink.put(b"TABL", 0, F.json_bytes(self._tables(final=True)), 6)
        sink.put(b"ENDT", 0, F.json_bytes({"end_ns": self._last_t, "words": self.n_words}), 6)
        out = self._out
        try:
            sink.close()
        finally:
            if not isinstance(out, io.BytesIO):
                out.close()
        self.closed = True
        if isinstance(out, io.BytesIO):
            self._trace = Trace.from_bytes(out.getvalue())
        else:
            self._trace = Trace.open(self.path)
        return self._trace

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def record(app_main: Callable[[], Any], until_ms: float, *, seed: int = 0,
           path: str | os.PathLike | None = None, meta: dict[str, Any] | None = None,
           **kernel_args: Any) -> tuple[Any, Trace]:
    """Run ``app_main`` on a fresh Kernel with a Recorder; returns ``(kernel, trace)``."""
    from emu.kernel import Kernel
    rec = Recorder(path, meta=meta)
    k = Kernel(seed=seed, monitors=[rec], **kernel_args)
    try:
        k.run(app_main, until_ms=until_ms)
    finally:
        k.close()
    return k, rec.close()
