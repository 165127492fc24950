"""Critical sections and scheduler suspension: portENTER/EXIT_CRITICAL on a portMUX spinlock
(spinning while the other core holds it; the bounded re-win of the releasing core),
vTaskSuspendAll/xTaskResumeAll, and what a core held off meanwhile (pending-ready tasks,
held-off tick timeouts, pended interrupts, a pending yield)."""

from __future__ import annotations

from typing import Any

from emu.errors import FreeRTOSError, TaskKilled
from emu.kernel.config import SPIN_REWIN_LIMIT
from emu.kernel.recording import _W_CRIT, _W_CRIT_EXIT
from emu.kernel.tcb import BLOCKED, RUNNING, Core


class CriticalSections:
    """Kernel mixin: portMUX critical sections, scheduler suspension, held-off work."""

    __slots__ = ()

    def enter_critical(self, mux: Any) -> None:
        """portENTER_CRITICAL: interrupts off on the caller's core, then take the spinlock."""
        if self._dying:
            raise TaskKilled()
        core = self._caller_core("portENTER_CRITICAL")
        if mux.deleted:
            self._misuse("portENTER_CRITICAL on a deleted portMUX")
        if core.crit == 0:
            core.crit_since = self.now_ns
        core.crit += 1
        core.crit_muxes.append(mux)
        if mux.owner is None or mux.owner is core:
            if mux.owner is None and mux.spinners:
                mux.rewins += 1  # taken back ahead of the other core's spin
            mux.owner = core
            mux.count += 1
            self._crit_event(core, mux, True, 0)
            return
        # the other core holds it: spin
        core.spin_mux = mux
        core.spin_since = self.now_ns
        mux.spinners.append(core)
        if self._isr_core is not None:
            self._isr_spin(core)
            return
        core.runnable = False
        self._switch_out()

    def exit_critical(self, mux: Any) -> None:
        """portEXIT_CRITICAL: release the spinlock; interrupts back on at nesting zero."""
        core = self._caller_core("portEXIT_CRITICAL")
        if mux.owner is not core or not core.crit_muxes:
            self._misuse("portEXIT_CRITICAL on a portMUX this core does not hold")
        core.crit -= 1
        for i in range(len(core.crit_muxes) - 1, -1, -1):
            if core.crit_muxes[i] is mux:
                del core.crit_muxes[i]
                break
        mux.count -= 1
        self._crit_event(core, mux, False, 0)
        if mux.count == 0:
            mux.owner = None
            if mux.spinners:
                # the releaser may run on and take it back at most SPIN_REWIN_LIMIT times in a
                # row; then the spinning core's compare-and-set wins, as on the chip
                if mux.rewins < SPIN_REWIN_LIMIT and self.choose("spin", 2) == 1:
                    self._at(self.now_ns, self._grant_spin, mux)
                else:
                    self._grant_spin(mux)
        if core.crit == 0:
            self._interrupts_on(core)

    def _grant_spin(self, mux: Any) -> None:
        if mux.owner is not None or not mux.spinners:
            return
        spinner = mux.spinners.pop(0)
        mux.rewins = 0
        mux.owner = spinner
        mux.count += 1
        spin = self.now_ns - spinner.spin_since
        spinner.spin_total_ns += spin
        spinner.spin_mux = None
        if spinner.isr_glet is not None:  # an ISR spun: it goes on where it spun
            self._crit_event(spinner, mux, True, spin)
            self._at(self.now_ns, self._resume_isr, spinner)
            return
        if spinner.current.state == RUNNING and not spinner.current.cost_left:
            spinner.runnable = True
        self._crit_event(spinner, mux, True, spin)

    def _crit_event(self, core: Core, mux: Any, enter: bool, spin: int) -> None:
        if self._mon:
            h = self._h
            rec = self._rec
            if rec is not None:  # Recorder.crit, inline
                o = rec._oget(mux)
                if o is None:
                    o = rec._obj(mux)
                w = rec._buf
                if enter:
                    w += (_W_CRIT, self.now_ns, core.id, o, spin)
                else:
                    w += (_W_CRIT_EXIT, self.now_ns, core.id, o)
                if len(w) >= rec._limit:
                    rec._flush()
            for hook in h.crit:
                hook(self.now_ns, core.id, mux, enter, spin)
            if h.sync:
                actor = core.isr_actor if core.in_isr else core.current  # the spinner on a grant
                for hook in h.sync:
                    hook(self.now_ns, actor, mux, not enter)

    def _interrupts_on(self, core: Core) -> None:
        self._release_pended(core)
        if core.yield_pending and not core.sched_suspended and self._isr_core is None:
            self._maybe_yield_core(core)

    def _release_pended(self, core: Core) -> None:
        """What the core held off: pending-ready tasks (once its scheduler runs), timeouts of
        held-off ticks, interrupts."""
        if core.pended_ready and not core.sched_suspended:
            pend0, core.pended_ready = core.pended_ready, []
            for t, gen, obj in pend0:  # xTaskResumeAll: in pending-list order
                if t.state == BLOCKED and t.wake_gen == gen:
                    self._make_ready(t, core.id, obj)
        if core.pended_wakes:
            pend, core.pended_wakes = core.pended_wakes, []
            for t in pend:
                self._timeout_one(t, t.wake_gen)
        if core.pended_isrs:
            pend2, core.pended_isrs = core.pended_isrs, []
            for args in pend2:
                self._run_isr(*args)

    def _maybe_yield_core(self, core: Core) -> None:
        cur = self._cur
        if cur is not None and cur.core == core.id:
            self._maybe_yield()
        else:
            core.yield_pending = False
            self._undispatch(core)
            self._reschedule(core)

    def _caller_core(self, what: str) -> Core:
        if self._isr_core is not None:
            return self._isr_core
        t = self._cur
        if t is None or t.core is None:
            raise FreeRTOSError(f"{what} outside a task")
        return self.cores[t.core]

    def suspend_all(self) -> None:
        """vTaskSuspendAll: no context switch on the calling core until xTaskResumeAll."""
        core = self._caller_core("vTaskSuspendAll")
        core.sched_suspended += 1

    def resume_all(self) -> bool:
        """xTaskResumeAll: returns True if it yielded."""
        core = self._caller_core("xTaskResumeAll")
        if core.sched_suspended == 0:
            self._misuse("xTaskResumeAll without vTaskSuspendAll")
        core.sched_suspended -= 1
        if core.sched_suspended == 0 and core.crit == 0:
            self._release_pended(core)
            had = core.yield_pending  # what xTaskResumeAll returns: it yielded
            if had and self._isr_core is None:
                self._maybe_yield_core(core)
            return had
        return False
