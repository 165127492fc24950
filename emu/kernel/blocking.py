"""Blocking and waking: a task blocks on an object for some ticks (or for ever), or waits
exactly some nanoseconds for I/O; timeouts fire on tick boundaries, together when they share
one; a waker readies it (or parks it on a pending-ready list while the scheduler is suspended).

The I/O wait has a fast path (:meth:`_skip_io`) for the common case that nothing can happen
before it ends; it reports and hashes exactly what the slow path would.
"""

from __future__ import annotations

import heapq
from typing import Any

from emu.errors import FreeRTOSError, TaskKilled
from emu.kernel.config import NS_PER_TICK, portMAX_DELAY
from emu.kernel.recording import _W_IO_WAIT, _W_NO_TASK, _W_READY, _W_WAKE
from emu.kernel.tcb import BLOCKED, READY, Core, Task

_heappush = heapq.heappush


class _Aborted:
    """What a blocked call gets back when xTaskAbortDelay ends its wait (false, as a timeout)."""

    __slots__ = ()

    def __bool__(self) -> bool:
        return False

    def __repr__(self) -> str:
        return "ABORTED"


ABORTED: Any = _Aborted()

_TIMEOUT_FN: Any = None  # Blocking._timeout (set below the class)


class Blocking:
    """Kernel mixin: blocking calls, I/O waits, timeouts and wakes."""

    __slots__ = ()

    def _check_may_block(self, what: str) -> Task:
        if self._dying:
            raise TaskKilled()
        if self._isr_core is not None:
            self._misuse(f"{what}: blocking call from an ISR")
        t = self._cur
        if t is None:
            raise FreeRTOSError(f"{what}: blocking call outside a task")
        core = self.cores[t.core]
        if core.crit:
            self._misuse(f"{what}: blocking call inside a critical section "
                         f"(portENTER_CRITICAL held on core {core.id})")
        if core.sched_suspended:
            self._misuse(f"{what}: blocking call with the scheduler suspended (vTaskSuspendAll)")
        return t

    def block(self, reason: str, obj: Any, ticks: int, checked: bool = False) -> Any:
        """Block the running task on ``obj`` for up to ``ticks`` ticks (portMAX_DELAY: forever).

        Returns what the waker passed to :meth:`wake`, or ``None`` on timeout. ``checked``:
        the caller already ran ``_check_may_block``.
        """
        t = self._cur
        if not checked and (t is None or self._dying or self._isr_core is not None
                            or self.cores[t.core].crit or self.cores[t.core].sched_suspended):
            t = self._check_may_block(reason)  # reports (or raises) what is wrong
        core = self.cores[t.core]
        core.runnable = False  # a task running Python code has no cost segment in flight
        t.core = None
        prio = t.prio
        dq = self.ready[prio]
        dq.remove(t)
        if not dq:
            self._mask &= ~(1 << prio)
        t.state = BLOCKED
        t.wait_obj = obj
        t.wait_reason = reason
        t.wake_result = None
        gen = t.wake_gen = t.wake_gen + 1
        now = self.now_ns
        if ticks >= portMAX_DELAY:
            t.forever = True
            self._n_active -= 1
        elif ticks <= 0:
            t.forever = False
            self._at(now, self._timeout, t, gen)
        else:
            t.forever = False
            b = self.boot_ns  # ticks count from the boot
            seq = self._seq = self._seq + 1  # _at, inline
            _heappush(self._heap, [((now - b) // NS_PER_TICK + int(ticks)) * NS_PER_TICK + b,
                                   seq, self._timeout, (t, gen), True])
        if self._mon:
            for hook in self._h.blocked_task_state:
                hook(now, t, BLOCKED, reason, obj)
        self._dispatch(core, self._select(core), reason, obj)
        self._switch_out()
        return t.wake_result

    def block_ns(self, ns: int, reason: str = "io", obj: Any = None) -> None:
        """Block the running task for exactly ``ns`` (an I/O wait; its core runs others)."""
        t = self._cur
        if t is None or self._dying or self._isr_core is not None \
                or self.cores[t.core].crit or self.cores[t.core].sched_suspended:
            t = self._check_may_block(reason)  # reports (or raises) what is wrong
        if ns <= 0:
            return
        wake = self.now_ns + int(ns)
        core = self.cores[t.core]
        if self._nothing_before(wake, core):
            self._skip_io(t, core, wake, reason, obj)
            return
        self._undispatch(core)
        self._remove_ready(t)
        t.state = BLOCKED
        t.wait_obj = obj
        t.wait_reason = reason
        t.forever = False
        t.wake_gen += 1
        self._at(self.now_ns + int(ns), self._io_done, t, t.wake_gen)
        if self._mon:
            for hook in self._h.blocked_task_state:
                hook(self.now_ns, t, BLOCKED, reason, obj)
        self._dispatch(core, self._select(core), reason, obj)
        self._switch_out()

    def _nothing_before(self, wake: int, core: Core) -> bool:
        """True if nothing can happen before ``wake``: no event due, the other core has no
        work now, and no other task could run on ``core`` meanwhile (the I/O fast path)."""
        heap = self._heap
        if heap and heap[0][0] <= wake:
            return False
        if self.cores[1 - core.id].runnable or (self._until is not None and wake > self._until):
            return False
        cid = core.id
        mask = self._mask
        ready = self.ready
        while mask:
            p = mask.bit_length() - 1
            for t in ready[p]:
                if t.state == READY and (t.affinity is None or t.affinity == cid):
                    return False
            mask &= ~(1 << p)
        return True

    def _skip_io(self, t: Task, core: Core, wake: int, reason: str, obj: Any) -> None:
        """An I/O wait with nothing in between: the core idles until ``wake``, then resumes
        ``t``; the monitors see (as ``io_wait``) the states and switches of the slow path."""
        hooks = self._h.io_wait
        rec = self._rec
        if rec is not None:  # Recorder.io_wait, inline
            a = t.id
            try:
                known = rec._prio[a] == t.prio
            except IndexError:
                known = False
            if known:
                r, o = rec._wait_ids(reason, obj)
                w = rec._buf
                w += (_W_IO_WAIT, self.now_ns, a, r, o, core.id, core.idle.id, wake)
                if len(w) >= rec._limit:
                    rec._flush()
            else:
                rec.io_wait(self.now_ns, wake, core.id, t, core.idle, reason, obj)
        if hooks:
            now = self.now_ns
            for hook in hooks:
                hook(now, wake, core.id, t, core.idle, reason, obj)
        # hashed as the slow path's two dispatches (the idle task now, ``t`` at ``wake``), so a
        # run's hash does not depend on where it was sliced (a slice end inside the wait takes
        # the slow path)
        self._hash = hash((hash((self._hash, self.now_ns, core.id, core.idle.id)), wake, core.id,
                           t.id))
        core.idle_since = wake  # the idle task ran until now (the watchdogs' idle hook)
        self.now_ns = wake

    def _io_done(self, t: Task, gen: int) -> None:
        if t.wake_gen != gen or t.state != BLOCKED:
            return
        t.wait_obj = None
        self._make_ready(t, t.last_core)

    def _timeout(self, t: Task, gen: int) -> None:
        """A wait's timeout event. The tick readies every task whose wait ends on it before
        any of them runs (xTaskIncrementTick walks the delayed list in its order), so the
        timeouts due at this instant are processed together, in the order they were set."""
        self._timeout_one(t, gen)
        heap = self._heap
        now = self.now_ns
        while heap:
            ev = heap[0]
            if ev[0] != now or getattr(ev[2], "__func__", None) is not _TIMEOUT_FN:
                return
            heapq.heappop(heap)
            self._timeout_one(*ev[3])

    def _timeout_one(self, t: Task, gen: int) -> None:
        if t.wake_gen != gen or t.state != BLOCKED:
            return
        c0 = self.cores[0]
        if c0.crit or c0.sched_suspended:
            c0.pended_wakes.append(t)  # the tick is held off; processed when core 0 allows it
            return
        obj = t.wait_obj
        if obj is None:
            t.wake_result = None
            t.wake_gen += 1
            self._make_ready(t, 0)
            return
        if hasattr(obj, "_unwait"):
            obj._unwait(t)
        t.wait_obj = None
        t.wake_result = None
        t.wake_gen += 1
        if hasattr(obj, "_after_timeout"):
            obj._after_timeout(t)
        self._make_ready(t, 0)

    def wake(self, t: Task, result: Any = True, obj: Any = None) -> None:
        """Unblock ``t`` with ``result`` (the object calls this; preemption follows the rules).

        If every core ``t`` may run on has its scheduler suspended, ``t`` goes to a pending-ready
        list (its pinned core's, else the waker's) and stays blocked until xTaskResumeAll, as
        xTaskRemoveFromEventList does."""
        if t.state != BLOCKED:
            return
        t.wake_result = result
        t.wait_obj = None
        t.wake_gen += 1
        if t.forever:
            self._n_active += 1
            t.forever = False
        aff = t.affinity
        if aff is not None:
            # fast path: a pinned task whose core idles and may switch takes it at once
            core = self.cores[aff]
            idle = core.current
            me = self._cur
            if idle.is_idle and not (core.crit or core.sched_suspended or core.in_isr) and (
                    me is None or me.core != aff or self._isr_core is not None) \
                    and self._first_ready(core, t):
                self.ready[t.prio].append(t)
                self._mask |= 1 << t.prio
                if self._mon:
                    self._announce_ready(t, obj)
                idle.state = READY
                idle.core = None
                self._dispatch(core, t)
                return
            if self.cores[aff].sched_suspended:
                self.cores[aff].pended_ready.append((t, t.wake_gen, obj))
                t.wait_reason = "pending_ready"
                return
        else:
            c0, c1 = self.cores
            if c0.sched_suspended and c1.sched_suspended:
                w = self._isr_core if self._isr_core is not None else (
                    self.cores[self._cur.core] if self._cur is not None
                    and self._cur.core is not None else c0)
                w.pended_ready.append((t, t.wake_gen, obj))
                t.wait_reason = "pending_ready"
                return
        self._make_ready(t, None, obj)

    def _announce_ready(self, t: Task, obj: Any) -> None:
        """Tell the monitors ``t`` is ready: woken by the actor's operation on ``obj`` (one
        ``woken`` call for wake and ready), or (``obj`` None) by time or the scheduler."""
        t.state = READY
        rec = self._rec
        if obj is not None:
            a = self.actor
            if rec is not None:  # Recorder.woken, inline
                try:
                    o = rec._oget(obj)
                except TypeError:
                    o = None
                if o is None:
                    o = rec._obj(obj)
                w = rec._buf
                w += (_W_WAKE, self.now_ns, _W_NO_TASK if a is None else a.id, o, t.id)
            for hook in self._h.woken:
                hook(self.now_ns, a, obj, t)
        else:
            if rec is not None:  # Recorder.task_state "ready", inline
                w = rec._buf
                w += (_W_READY, self.now_ns, t.id)
            for hook in self._h.task_state:
                hook(self.now_ns, t, READY, None, None)


_TIMEOUT_FN = Blocking._timeout
