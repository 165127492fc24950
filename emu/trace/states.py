"""Task states and core occupancy derived from the records, shared by the timeline and analysis.

The kernel reports ready/blocked/suspended/deleted (STATE, DELETE; a WAKE makes its task
ready) and the task each core runs
(SWITCH); a task is "running" while a core runs it, and "ready" again when it is switched out
without having blocked (preemption). :class:`Sched` replays that and calls :meth:`changed`
for every task transition and :meth:`core_changed` for every core switch.
"""

from __future__ import annotations

from collections.abc import Callable

from emu.trace import format as F
from emu.trace.reader import Trace

NEW, READY, BLOCKED, SUSPENDED, DELETED, RUNNING = (F.NEW, F.READY, F.BLOCKED, F.SUSPENDED,
                                                    F.DELETED, F.RUNNING)

#: More cores than any trace of this machine can have (a larger id is a damaged record).
MAX_CORES = 64


class Sched:
    """Replays task states; subclasses override :meth:`changed` and :meth:`core_changed`."""

    def __init__(self, trace: Trace) -> None:
        n = len(trace.tasks)
        self.trace = trace
        self.state = [NEW] * n
        self.reason = [-1] * n
        self.wobj = [-1] * n
        self.on_core = [-1] * n
        self.running: list[int] = []
        self.idle = [t.is_idle for t in trace.tasks]

    def changed(self, t: int, task: int, old: int, new: int) -> None:
        """``task`` went from state ``old`` to ``new`` at ``t`` (reason/wobj/on_core are set)."""

    def core_changed(self, t: int, core: int, old: int, new: int) -> None:
        """``core`` stopped running task ``old`` (-1: nothing) and runs ``new`` (-1: nothing)."""

    def _set(self, t: int, task: int, new: int) -> None:
        old = self.state[task]
        if old == new and new != BLOCKED:
            return
        self.state[task] = new
        self.changed(t, task, old, new)

    def start(self, t: int, boot: int) -> None:
        """A (re)boot: every task of the previous boot is gone."""
        for c, task in enumerate(self.running):
            if task >= 0:
                self.running[c] = -1
                self.core_changed(t, c, task, -1)
        for task, st in enumerate(self.state):
            if st not in (NEW, DELETED):
                self.on_core[task] = -1
                self._set(t, task, DELETED)

    def switch(self, t: int, core: int, nxt: int) -> None:
        """``core`` runs ``nxt`` from ``t``."""
        run = self.running
        if not 0 <= core < MAX_CORES:
            raise IndexError(f"core {core} out of range")
        while len(run) <= core:
            run.append(-1)
        prev = run[core]
        if prev == nxt:
            return
        run[core] = nxt
        self.core_changed(t, core, prev, nxt)
        if prev >= 0 and self.state[prev] == RUNNING:
            self.on_core[prev] = -1
            self._set(t, prev, READY)
        self.on_core[nxt] = core
        self._set(t, nxt, RUNNING)

    def set_state(self, t: int, task: int, st: int, reason: int, obj: int) -> None:
        """A STATE record."""
        self.reason[task] = reason
        self.wobj[task] = obj
        if st != READY or self.state[task] != RUNNING:
            self.on_core[task] = -1
        self._set(t, task, st)

    def feed(self, ev: tuple) -> None:
        """Apply one record (other codes are ignored)."""
        code = ev[0]
        if code == F.SWITCH:
            self.switch(ev[1], ev[2], ev[3])
        elif code == F.STATE:
            self.set_state(ev[1], ev[2], ev[3], ev[4], ev[5])
        elif code == F.WAKE:
            self.set_state(ev[1], ev[4], READY, -1, -1)
        elif code == F.DELETE:
            self.on_core[ev[2]] = -1
            self._set(ev[1], ev[2], DELETED)
        elif code == F.START:
            self.start(ev[1], ev[2])


class LoadBins:
    """Busy time per core in fixed windows; ``emit(core, start, width, busy_ns, count)`` reports
    ``count`` consecutive windows of ``width`` from ``start`` with ``busy_ns`` busy each."""

    def __init__(self, width_ns: int, emit: Callable[[int, int, int, int, int], None],
                 start_ns: int = 0) -> None:
        self.width = max(1, int(width_ns))
        self.emit = emit
        self.origin = start_ns
        self.bin: list[int] = []
        self.acc: list[int] = []
        self.since: list[int] = []

    def _core(self, core: int) -> None:
        if not 0 <= core < MAX_CORES:
            raise IndexError(f"core {core} out of range")
        while len(self.acc) <= core:
            self.acc.append(0)
            self.since.append(-1)
            self.bin.append(self.origin)

    def _advance(self, core: int, t: int) -> None:
        w, b = self.width, self.bin[core]
        if t < b + w:
            return
        since = self.since[core]
        end = b + w
        busy = self.acc[core] + (end - max(since, b) if since >= 0 else 0)
        self.emit(core, b, w, busy, 1)
        n = (t - end) // w
        if n:
            self.emit(core, end, w, w if since >= 0 else 0, n)
        self.bin[core] = end + n * w
        self.acc[core] = 0

    def advance(self, t: int) -> None:
        """Close every core's windows that end by ``t``."""
        for core in range(len(self.acc)):
            self._advance(core, t)

    def set(self, t: int, core: int, busy: bool) -> None:
        """``core`` becomes busy (or idle) at ``t``."""
        self._core(core)
        self._advance(core, t)
        since = self.since[core]
        if busy:
            if since < 0:
                self.since[core] = t
        elif since >= 0:
            self.acc[core] += t - max(since, self.bin[core])
            self.since[core] = -1

    def finish(self, t_end: int) -> None:
        """Close every window up to ``t_end`` (a last partial window keeps its true width)."""
        for core in range(len(self.acc)):
            self._advance(core, t_end)
            b = self.bin[core]
            if t_end > b:
                since = self.since[core]
                busy = self.acc[core] + (t_end - max(since, b) if since >= 0 else 0)
                self.emit(core, b, t_end - b, busy, 1)
                self.bin[core] = t_end
                self.acc[core] = 0
                if since >= 0:
                    self.since[core] = t_end
