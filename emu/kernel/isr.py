"""Interrupts: a device raises one on a core; its handler runs as an ISR in a greenlet of its
own (held off while the core is in a critical section), so that it can spin on a portMUX the
other core holds and resume where it spun; a yield it requested is honoured on its exit."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from greenlet import greenlet

from emu.errors import StopRun, TaskKilled
from emu.kernel.event_loop import Handle
from emu.kernel.tcb import RUNNING, Core


class Interrupts:
    """Kernel mixin: raising and running ISRs, and an ISR's spin on a portMUX."""

    __slots__ = ()

    def raise_interrupt(self, core_id: int, handler: Callable, *args: Any,
                        at_ns: int | None = None, name: str = "isr") -> Handle:
        """A device raises an interrupt on ``core_id``; ``handler(*args)`` runs as an ISR."""
        return self.call_at(self.now_ns if at_ns is None else at_ns, self._run_isr,
                            core_id, handler, args, name, waker=True)

    def _run_isr(self, core_id: int, handler: Callable, args: tuple, name: str) -> None:
        core = self.cores[core_id]
        if core.crit or core.isr_glet is not None:
            core.pended_isrs.append((core_id, handler, args, name))
            return
        # its own greenlet, so that it can spin on a portMUX held by the other core
        greenlet(self._isr_body, greenlet.getcurrent()).switch(core, handler, args, name)

    def _isr_body(self, core: Core, handler: Callable, args: tuple, name: str) -> None:
        core_id = core.id
        prev_isr = self._isr_core
        self._isr_core = core
        self.actor = core.isr_actor
        core.in_isr = True
        if self._mon:
            if self._rec is not None:
                self._rec.isr(self.now_ns, core_id, name, True)
            for hook in self._h.isr:
                hook(self.now_ns, core_id, name, True)
        try:
            handler(*args)
        except (StopRun, TaskKilled):
            raise
        except BaseException as e:  # noqa: BLE001
            self._crash(core.isr_actor, e)
        finally:
            core.in_isr = False
            self._isr_core = prev_isr
            self.actor = self._cur if prev_isr is None else prev_isr.isr_actor
            if self._mon:
                if self._rec is not None:
                    self._rec.isr(self.now_ns, core_id, name, False)
                for hook in self._h.isr:
                    hook(self.now_ns, core_id, name, False)
        if core.yield_pending and self._can_preempt(core):
            core.yield_pending = False
            cur = core.current
            self._undispatch(core)
            nxt = self._select(core)
            self._dispatch(core, nxt if nxt is not cur else cur)

    def _isr_spin(self, core: Core) -> None:
        """An ISR spins on a portMUX the other core holds: its core runs nothing else (the
        interrupted task's cost is paused) until the grant resumes the ISR where it spun."""
        saved = (self._isr_core, self.actor, self._cur)
        was_runnable, core.runnable = core.runnable, False
        cur = core.current
        if cur.cost_left:  # the core spins instead of running the task: pause its segment
            if not cur.cost_deadline:
                cur.cost_left = max(0, cur.cost_end - self.now_ns)
            cur.cost_gen += 1
        core.isr_glet = greenlet.getcurrent()
        self._isr_core = None
        self._cur = self.actor = None
        self._sched.switch()  # _grant_spin schedules _resume_isr
        self._isr_core, self.actor, self._cur = saved
        if cur.cost_left and cur.state == RUNNING and cur.core == core.id:
            self._start_cost(cur)
        else:
            core.runnable = was_runnable

    def _resume_isr(self, core: Core) -> None:
        g, core.isr_glet = core.isr_glet, None
        g.switch()
        self._cur = self.actor = None  # back in the event loop, whoever ran meanwhile
