"""The inline recording seam: the kernel's event entry points for devices, buses and users
(Serial lines, events, RTOS API calls, I2C segments, signals, ranges), each written straight
into an inline recorder's words and then passed to the monitors' hooks.

An inline recorder (:class:`emu.trace.recorder.Recorder`, ``records_inline``) has its hook
methods' words written by the kernel itself: here, and inline in the hot paths of the
scheduler (a switch), blocking (a wake, a ready, an I/O wait) and critical sections, which
import their record codes from this module. The inline code looks an object up with the
recorder's ``_oget`` and registers it with ``_obj`` on a miss (``_obj`` keys an unhashable
object by identity, as the hook methods do).
"""

from __future__ import annotations

import zlib
from typing import Any

from emu.kernel.tcb import READY
from emu.trace import format as _tf

# Words the kernel writes for an inline recorder: record codes of emu.trace.format.
_W_SWITCH, _W_BLOCKED, _W_IO_WAIT, _W_WAKE = _tf.SWITCH, _tf.W_BLOCKED, _tf.W_IO_WAIT, _tf.WAKE
_W_API, _W_API_FAIL, _W_CRIT, _W_CRIT_EXIT = _tf.API, _tf.W_API_FAIL, _tf.CRIT, _tf.W_CRIT_EXIT
_W_EVENT, _W_I2C, _W_SIGNAL, _W_RANGE = _tf.EVENT, _tf.W_I2C, _tf.W_SIGNAL, _tf.W_RANGE
_W_READY, _W_NONE, _W_NO_TASK = _tf.STATE_DISK[READY], _tf.NONE, _tf.NO_TASK


def _inline_recorder(monitors: tuple) -> Any:
    """The first monitor the kernel records for itself (``records_inline``), or None."""
    for m in monitors:
        if getattr(m, "records_inline", False):
            return m
    return None


class Recording:
    """Kernel mixin: the event entry points, recorded inline and passed to the monitors."""

    __slots__ = ()

    def serial_write_line(self, line: str) -> None:
        """A complete Serial line, recorded with its virtual timestamp."""
        self.log.append(line)
        self.log_times.append(self.now_ns)
        self._hash = hash((self._hash, zlib.crc32(line.encode())))
        if self._mon:
            if self._rec is not None:
                self._rec_event("serial", {"line": line})
            for hook in self._h.event:
                hook(self.now_ns, self.actor, "serial", {"line": line})

    def event(self, kind: str, fields: dict[str, Any] | None = None, /, **kw: Any) -> None:
        """A device, bus or user event for the monitors and the trace: its fields as keywords,
        or as a dict the monitors may keep (pass a fresh one)."""
        if self._rec is not None:
            if fields is None:
                fields = kw
            self._rec_event(kind, fields)
        hooks = self._h.event
        if hooks:
            a = self.actor
            if fields is None:
                fields = kw
            for hook in hooks:
                hook(self.now_ns, a, kind, fields)

    def _rec_event(self, kind: str, fields: Any) -> None:
        """Recorder.event, inline: the record, and its fields kept for the chunk."""
        rec = self._rec
        a = self.actor
        k = rec._sget(kind)
        if k is None:
            k = rec._str(kind)
        rec._fields.append(fields)
        w = rec._buf
        w += (_W_EVENT, self.now_ns, _W_NO_TASK if a is None else a.id, k)
        if len(w) >= rec._limit:
            rec._flush()

    def _api_event(self, op: str, obj: Any, ok: bool, value: Any = None,
                   sync: bool | None = None) -> None:
        """Report the actor's RTOS API event ``op`` on ``obj`` to the monitors; ``sync`` True:
        it released ``obj`` (the edge is reported first), False: it acquired it (after)."""
        h = self._h
        a = self.actor
        t = self.now_ns
        if sync is True:
            for hook in h.sync:
                hook(t, a, obj, True)
        rec = self._rec
        if rec is not None:  # Recorder.api, inline
            p = rec._sget(op)
            if p is None:
                p = rec._str(op)
            o = rec._oget(obj)  # kernel objects hash by identity
            if o is None:
                o = rec._obj(obj)
            v = value
            if v.__class__ is not int:  # counts, depths and masks; None for "no value"
                v = int(v) if isinstance(v, int) else _W_NONE
            w = rec._buf
            w += (_W_API if ok else _W_API_FAIL, t, _W_NO_TASK if a is None else a.id, p, o, v)
            if len(w) >= rec._limit:
                rec._flush()
        for hook in h.api:
            hook(t, a, op, obj, ok, value)
        if sync is False:
            for hook in h.sync:
                hook(t, a, obj, False)

    @property
    def wants_events(self) -> bool:
        """Whether a monitor takes :meth:`event` (so callers can skip building one)."""
        return bool(self._h.event) or self._rec is not None

    def i2c_event(self, bus: str, addr: int, rw: str, nbytes: int, start_ns: int, dur_ns: int,
                  result: str) -> None:
        """An I2C transaction segment for the monitors and the trace (an "i2c" event)."""
        rec = self._rec
        if rec is not None:  # Recorder.i2c, inline
            sget = rec._sget
            b, r, res = sget(bus), sget(rw), sget(result)
            if b is None or r is None or res is None:
                b, r, res = rec._str(bus), rec._str(rw), rec._str(result)
            a = self.actor
            w = rec._buf
            w += (_W_I2C, self.now_ns, _W_NO_TASK if a is None else a.id, b, addr, r, nbytes,
                  start_ns, dur_ns, res)
            if len(w) >= rec._limit:
                rec._flush()
        hooks = self._h.i2c
        if hooks:
            a = self.actor
            for hook in hooks:
                hook(self.now_ns, a, bus, addr, rw, nbytes, start_ns, dur_ns, result)

    def signal_event(self, name: str, value: Any) -> None:
        """A device signal changed (a "signal" event: VCD variable, Perfetto counter)."""
        rec = self._rec
        if rec is not None:  # Recorder.signal, inline: the value kept for the chunk
            n = rec._sget(name)
            if n is None:
                n = rec._str(name)
            rec._fields.append(value)
            a = self.actor
            w = rec._buf
            w += (_W_SIGNAL, self.now_ns, _W_NO_TASK if a is None else a.id, n)
            if len(w) >= rec._limit:
                rec._flush()
        hooks = self._h.signal
        if hooks:
            a = self.actor
            for hook in hooks:
                hook(self.now_ns, a, name, value)

    def range_event(self, name: str, begin: bool) -> None:
        """A user range without arguments opened or closed (a "range" event)."""
        rec = self._rec
        if rec is not None:  # Recorder.range, inline
            n = rec._sget(name)
            if n is None:
                n = rec._str(name)
            a = self.actor
            w = rec._buf
            w += (_W_RANGE, self.now_ns, _W_NO_TASK if a is None else a.id, n, 1 if begin else 0)
            if len(w) >= rec._limit:
                rec._flush()
        hooks = self._h.range
        if hooks:
            a = self.actor
            for hook in hooks:
                hook(self.now_ns, a, name, begin)
