"""The SMP scheduler, as ESP-IDF's FreeRTOS: per-priority ready lists with a bit mask, core
selection, dispatch, preemption (a task made ready preempts at once: the waking core first,
then the other), round-robin ticks for equal priorities, and the switch between greenlets.

These are the hottest paths of every run: the monitors' inline recording of a switch is
written into :meth:`_dispatch` itself (see :mod:`emu.kernel.recording`), and the common cases
of :meth:`_check_rr` and :meth:`_preempt_for` are inlined where they are called.
"""

from __future__ import annotations

from typing import Any

from emu.errors import TaskKilled
from emu.kernel.config import NS_PER_TICK, configMAX_PRIORITIES
from emu.kernel.recording import _W_BLOCKED, _W_SWITCH
from emu.kernel.tcb import DELETED, READY, RUNNING, Core, Task

_SWITCHED: Any = object()  # a dispatch not caused by the previous task blocking


class Scheduler:
    """Kernel mixin: ready lists, selection, dispatch, preemption, round-robin, switching."""

    __slots__ = ()

    def _best_ready_prio(self, cid: int) -> int:
        """Highest priority of a ready task core ``cid`` may run (-1: only idle)."""
        for p in range(configMAX_PRIORITIES - 1, -1, -1):
            for t in self.ready[p]:
                if t.state == READY and (t.affinity is None or t.affinity == cid):
                    return p
        return -1

    def _remove_ready(self, task: Task) -> None:
        dq = self.ready[task.prio]
        try:
            dq.remove(task)
        except ValueError:
            return
        if not dq:
            self._mask &= ~(1 << task.prio)

    def _add_ready(self, task: Task) -> None:
        self.ready[task.prio].append(task)
        self._mask |= 1 << task.prio

    def _select(self, core: Core) -> Task:
        """The first ready task of the highest priority this core may run (moved to the end)."""
        cid = core.id
        ready = self.ready
        mask = self._mask
        while mask:
            p = mask.bit_length() - 1
            dq = ready[p]
            for t in dq:
                if t.state == READY and (t.affinity is None or t.affinity == cid):
                    if dq[-1] is not t:
                        dq.remove(t)
                        dq.append(t)
                    return t
            mask &= ~(1 << p)
        return core.idle  # pragma: no cover - idle is always ready

    def _dispatch(self, core: Core, t: Task, reason: Any = _SWITCHED, obj: Any = None) -> None:
        """Run ``t`` on ``core``; with ``reason``, the previous task just blocked (on ``obj``)."""
        prev = core.current
        core.current = t
        t.state = RUNNING
        cid = core.id
        t.core = cid
        now = self.now_ns
        self._hash = hash((self._hash, now, cid, t.id))
        if t.is_idle:
            core.runnable = False
            core.idle_since = now
        else:
            t.last_core = cid
            if t.cost_left:
                core.runnable = False
                self._start_cost(t)
            else:
                core.runnable = core.spin_mux is None
            dq = self.ready[t.prio]
            if len(dq) > 1:  # _check_rr, inline
                ev = core.tick_ev
                if ev is None or ev[2] is None:
                    for o in dq:
                        if o.state == READY and (o.affinity is None or o.affinity == cid):
                            self._arm_rr_tick(core)
                            break
        if prev is not t and self._mon:
            rec = self._rec
            if rec is not None:  # Recorder.switch / .blocked, inline
                b = t.id
                try:
                    known = rec._prio[b] == t.prio
                except IndexError:
                    known = False
                if not known:
                    if reason is _SWITCHED:
                        rec.switch(now, cid, prev, t)
                    else:
                        rec.blocked(now, prev, reason, obj, cid, t)
                else:
                    w = rec._buf
                    if reason is _SWITCHED:
                        w += (_W_SWITCH, now, cid, b)
                    else:
                        r, o = rec._wait_ids(reason, obj)
                        w += (_W_BLOCKED, now, prev.id, r, o, cid, b)
                    if len(w) >= rec._limit:
                        rec._flush()
            if reason is _SWITCHED:
                for hook in self._h.switch:
                    hook(now, cid, prev, t)
            else:
                h = self._h
                for hook in h.blocked:
                    hook(now, prev, reason, obj, cid, t)
                for hook in h.blocked_switch:
                    hook(now, cid, prev, t)

    def _undispatch(self, core: Core) -> None:
        t = core.current
        if t.cost_left:
            if not t.cost_deadline:  # a busy-wait keeps its absolute deadline
                t.cost_left = max(0, t.cost_end - self.now_ns)
            t.cost_gen += 1
        core.runnable = False
        if t.state == RUNNING:
            t.state = READY
        t.core = None

    def _reschedule(self, core: Core) -> None:
        """Pick what ``core`` runs now (its current task must already be undispatched)."""
        self._dispatch(core, self._select(core))

    def _can_preempt(self, core: Core) -> bool:
        return not (core.crit or core.sched_suspended or core.in_isr)

    def _make_ready(self, t: Task, waker_core: int | None = None, obj: Any = None) -> None:
        """Put ``t`` in its ready list and apply ESP-IDF's preemption rules (``obj``: what the
        operation that woke it was on, for the monitors)."""
        t.state = READY
        prio = t.prio
        self.ready[prio].append(t)
        self._mask |= 1 << prio
        if self._mon:
            self._announce_ready(t, obj)
        aff = t.affinity
        if aff is not None:
            # fast path (what _preempt_for does here): a pinned task whose core idles and may
            # switch runs at once
            core = self.cores[aff]
            idle = core.current
            if idle.is_idle and not (core.crit or core.sched_suspended or core.in_isr) \
                    and self._first_ready(core, t):
                idle.state = READY
                idle.core = None
                self._dispatch(core, t)
                return
        self._preempt_for(t, waker_core)

    def _first_ready(self, core: Core, t: Task) -> bool:
        """Whether ``core`` would select ``t``: no other ready task it may run has a higher
        priority or is ahead of ``t`` in its ready list (ESP-IDF selects by priority, then in
        ready-list order)."""
        prio = t.prio
        mask = self._mask >> prio
        if not mask:
            return True
        cid = core.id
        ready = self.ready
        p = prio
        while mask:
            if mask & 1:
                for o in ready[p]:
                    if o is t:
                        break
                    if o.state == READY and (o.affinity is None or o.affinity == cid):
                        return False
            mask >>= 1
            p += 1
        return True

    def _preempt_for(self, t: Task, waker_core: int | None = None) -> None:
        aff = t.affinity
        if aff is not None:  # pinned: only its core to consider, whoever woke it
            core = self.cores[aff]
            cur = core.current
            if t.prio > cur.prio or cur.is_idle:
                self._yield_core(core, t)
            else:
                self._check_rr(core)
            return
        if waker_core is None:
            if self._isr_core is not None:
                waker_core = self._isr_core.id
            elif self._cur is not None and self._cur.core is not None:
                waker_core = self._cur.core
            else:
                waker_core = 0
        order = (waker_core, 1 - waker_core)
        cores = self.cores
        for cid in order:
            core = cores[cid]
            cur = core.current
            if t.prio > cur.prio or cur.is_idle:
                self._yield_core(core, t)
                if core.sched_suspended:
                    self._tick_pickup(cores[1 - cid], t)
                return
        for cid in order:
            self._check_rr(cores[cid])

    def _tick_pickup(self, core: Core, t: Task) -> None:
        """The other core's scheduler is suspended and holds ``t`` off: ``core``'s next tick
        switches to it if it outranks what ``core`` runs (xTaskIncrementTickOtherCores)."""
        cur = core.current
        if t.prio > cur.prio or cur.is_idle:
            ev = core.tick_ev
            if ev is None or ev[2] is None:
                self._arm_rr_tick(core)

    def _yield_core(self, core: Core, woken: Task | None = None) -> None:
        """Make ``core`` reselect: now if it is not executing code, else at the next chance.

        ``woken``: the task that caused it; an idle core takes it without a search when no
        other ready task it may run comes first.
        """
        if core.crit or core.sched_suspended or core.in_isr:
            core.yield_pending = True
            return
        cur = self._cur
        if self._isr_core is None and cur is not None and cur.core == core.id \
                and cur.state == RUNNING:
            core.yield_pending = True  # the caller yields when its API call finishes
            return
        idle = core.current
        self._undispatch(core)
        if woken is not None and idle.is_idle and self._first_ready(core, woken):
            self._dispatch(core, woken)
        else:
            self._reschedule(core)

    def _maybe_yield(self) -> None:
        """Called at the end of an API call: honour a pending yield of the caller's core."""
        t = self._cur
        if t is None or self._isr_core is not None:
            return
        cid = t.core
        if cid is None:
            return
        core = self.cores[cid]
        if not core.yield_pending or core.crit or core.sched_suspended or core.in_isr:
            return
        core.yield_pending = False
        self._undispatch(core)
        self._reschedule(core)
        if core.current is t:
            core.runnable = False  # still ours: keep running without a switch
        else:
            self._switch_out()

    def _switch_out(self) -> None:
        """Leave the running task; it resumes when it is run again.

        If another core has work at this same instant, switch to it directly (half the
        greenlet switches of going through the scheduler); otherwise return to the scheduler.
        """
        if self._dying:
            raise TaskKilled()
        me = self._cur
        c0, c1 = self.cores
        if self._stop or self._restart_pending or not (c0.runnable or c1.runnable):
            self._sched.switch()
        else:
            nxt = self._pick_runnable()
            if nxt is None:
                self._sched.switch()
            elif nxt is not me:
                self._cur = self.actor = nxt
                nxt.glet.switch(nxt)
        if self._dying or (me is not None and me.state == DELETED):
            raise TaskKilled()

    def _pick_runnable(self) -> Task | None:
        """The task to run now: a runnable core's current task (the "order" choice if both)."""
        c0, c1 = self.cores
        if c0.runnable:
            core = c1 if c1.runnable and self.choose("order", 2) else c0
        elif c1.runnable:
            core = c1
        else:
            return None
        core.runnable = False
        now = self.now_ns
        if now == self._last_instant:
            self._same_instant += 1
            if self._same_instant > self.livelock_limit:
                self._cur = self.actor = core.current
                self.report("livelock", f"task '{core.current.name}' ran "
                            f"{self.livelock_limit} times without virtual time advancing (a "
                            f"busy loop with no delay or cost?)", severity="failure")
                return None
        else:
            self._last_instant = now
            self._same_instant = 0
        return core.current

    def _check_rr(self, core: Core) -> None:
        """Ensure a tick event on ``core`` while an equal-priority task waits for it."""
        cur = core.current
        dq = self.ready[cur.prio]
        if len(dq) < 2 or cur.is_idle:
            return
        if core.tick_ev is not None and core.tick_ev[2] is not None:
            return
        cid = core.id
        for t in dq:
            if t.state == READY and (t.affinity is None or t.affinity == cid):
                break
        else:
            return
        self._arm_rr_tick(core)

    def _arm_rr_tick(self, core: Core) -> None:
        """Schedule ``core``'s next tick (a round-robin point)."""
        cid = core.id
        period = NS_PER_TICK
        phase = self.boot_ns + (self.tick_phase_ns if cid == 1 else 0)
        n = (self.now_ns - phase) // period + 1
        core.tick_ev = self._at(n * period + phase, self._tick, core)

    def _tick(self, core: Core) -> None:
        core.tick_ev = None
        if not self._can_preempt(core):
            core.yield_pending = True
            return
        cur = core.current
        self._undispatch(core)
        nxt = self._select(core)
        if nxt is cur:
            self._dispatch(core, cur)
        else:
            self._dispatch(core, nxt)
