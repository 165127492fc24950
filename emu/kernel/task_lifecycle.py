"""The task lifecycle: create, run (the greenlet's body), delete, suspend, resume, abort a
delay, and change a priority (with the preemption it causes).

A task is created ready (or, for a service task, already blocked on its queue); its
greenlet runs :meth:`_task_main` until it returns, crashes or is killed; deletion takes it
out of the scheduler and releases what it holds.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from greenlet import greenlet

from emu.errors import FreeRTOSError, StopRun, TaskKilled
from emu.kernel.blocking import ABORTED
from emu.kernel.config import configMAX_PRIORITIES, tskNO_AFFINITY
from emu.kernel.restart import _Restart
from emu.kernel.sites import caller_site
from emu.kernel.tcb import BLOCKED, DELETED, READY, RUNNING, SUSPENDED, Task


class TaskLifecycle:
    """Kernel mixin: task creation, deletion, suspension, resumption and priorities."""

    __slots__ = ()

    def _new_task(self, name: str, fn: Callable | None, arg: Any, stack: int, prio: int,
                  affinity: int | None, site: str) -> Task:
        t = Task(self._next_tid, name, fn, arg, stack, prio, affinity, site)
        self._next_tid += 1
        self.tasks.append(t)
        self.ready[prio].append(t)
        self._mask |= 1 << prio
        return t

    def create_task(self, fn: Callable, name: str, stack: int, arg: Any, prio: int,
                    affinity: int | None, site: str | None = None,
                    system: bool = False, waits_on: Any = None) -> Task:
        """Create a task and make it ready (xTaskCreatePinnedToCore and friends). ``system``:
        a service task of the RTOS ("Tmr Svc", "esp_timer"): it does not keep a run alive.
        ``waits_on``: a queue the new task starts blocked on for ever, as if it had run to its
        first receive (its first run, zero time, is skipped: no switch, no choice point)."""
        if self._dying:
            raise TaskKilled()
        if not 0 <= prio < configMAX_PRIORITIES:
            self._misuse(f"priority {prio} out of range 0..{configMAX_PRIORITIES - 1} "
                         f"for task {name!r}")
        if affinity == tskNO_AFFINITY:
            affinity = None
        if affinity is not None and affinity not in (0, 1):
            self._misuse(f"core id {affinity} out of range (0, 1 or tskNO_AFFINITY) "
                         f"for task {name!r}")
        if not callable(fn):
            self._misuse(f"task function for {name!r} is not callable")
        t = self._new_task(str(name)[:16], fn, arg, int(stack), prio, affinity,
                           site or caller_site(3))
        t.state = BLOCKED  # not yet in the scheduler's view; _make_ready below
        self._remove_ready(t)
        t.glet = greenlet(self._task_main, self._sched)
        if system:
            t.extra["system"] = True
        else:
            self._n_alive += 1
        if self._mon:
            for hook in self._h.task_create:
                hook(self.now_ns, t, self.actor)
        if waits_on is not None:
            t.wait_obj = waits_on
            t.wait_reason = "receive"
            t.forever = True
            t.wake_gen += 1
            waits_on.receivers.add(t)  # (monitors hear of it when it is first woken: a
            return t  # "blocked" state is only ever reported for the task leaving its core)
        self._n_active += 1
        self._make_ready(t)
        self._maybe_yield()
        return t

    def _task_main(self, task: Task) -> None:
        try:
            task.fn(task.arg)
            if not task.extra.get("main") and self.task_return == "abort":
                self._crash(task, FreeRTOSError(
                    f"FreeRTOS Task \"{task.name}\" should not return, Aborting now!"),
                    kind="misuse", tb=False)
        except TaskKilled:
            return
        except _Restart:
            return
        except StopRun:
            return
        except BaseException as e:  # noqa: BLE001 - a task crash is a report, not a kernel error
            self._crash(task, e)
        if task.state != DELETED and not self._dying:
            self._finish(task)

    def delete_task(self, task: Task | None) -> None:
        """vTaskDelete: ``None`` deletes the caller (which does not return)."""
        me = self._cur
        if task is None:
            if me is None or self._isr_core is not None:
                self._misuse("vTaskDelete(NULL) outside a task")
            task = me
        if task.is_idle:
            self._misuse("the idle task cannot be deleted")
        if task.state == DELETED:
            self._misuse(f"vTaskDelete on task {task.name!r} that is already deleted")
        self._finish(task)
        if task is me:
            self._switch_out()
        elif task.glet is not None and task.glet:
            self._at(self.now_ns, self._reap, task)

    def _finish(self, task: Task) -> None:
        self._remove_from_sched(task)
        if task.held:
            for mtx in list(task.held):
                mtx._holder_deleted(task)
        task.state = DELETED
        if not task.extra.get("system"):
            self._n_alive -= 1
        if self._mon:
            for hook in self._h.task_delete:
                hook(self.now_ns, task)

    def _reap(self, task: Task) -> None:
        g = task.glet
        if g is not None and not g.dead:
            prev = self._cur
            self._cur = self.actor = task
            try:
                g.throw(TaskKilled())
            finally:
                self._cur = self.actor = prev

    @staticmethod
    def _counted(t: Task) -> bool:
        """Whether ``t`` counts as active (can still make progress) for deadlock detection."""
        return t.state in (READY, RUNNING) or (t.state == BLOCKED and not t.forever)

    def _remove_from_sched(self, task: Task) -> None:
        """Take ``task`` out of the ready lists, its core and any wait list."""
        if self._counted(task):
            self._n_active -= 1
        st = task.state
        if st == RUNNING:
            core = self.cores[task.core]
            self._undispatch(core)
            self._remove_ready(task)
            self._reschedule(core)
        elif st == READY:
            self._remove_ready(task)
        elif st == BLOCKED:
            obj = task.wait_obj
            if obj is not None and hasattr(obj, "_unwait"):
                obj._unwait(task)
            task.wake_gen += 1
            task.forever = False

    def suspend_task(self, task: Task | None) -> None:
        """vTaskSuspend (``None``: the caller)."""
        me = self._cur if self._isr_core is None else None
        if task is None:
            if me is None:
                self._misuse("vTaskSuspend(NULL) outside a task")
            task = me
        if task.state in (SUSPENDED, DELETED):
            return
        if task is me:
            self._check_may_block("vTaskSuspend")
        self._remove_from_sched(task)
        task.wake_result = None
        task.wait_obj = None
        task.state = SUSPENDED
        if self._mon:
            if self._rec is not None:
                self._rec.task_state(self.now_ns, task, SUSPENDED, "suspended", None)
            for hook in self._h.task_state:
                hook(self.now_ns, task, SUSPENDED, "suspended", None)
        if task is me:
            self._switch_out()

    def abort_delay(self, task: Task) -> bool:
        """xTaskAbortDelay: end ``task``'s wait as a timeout ends it (its call returns failure);
        False if it is not blocked (or already woken and pending-ready)."""
        if task is None:
            self._misuse("xTaskAbortDelay: NULL task handle")
        if task.state != BLOCKED or task.wait_reason == "pending_ready":
            return False
        obj = task.wait_obj
        if obj is not None:
            if hasattr(obj, "_unwait"):
                obj._unwait(task)
            if hasattr(obj, "_after_timeout"):
                task.wait_obj = None
                obj._after_timeout(task)  # a mutex taker's inheritance is undone as on timeout
        self.wake(task, ABORTED, None)
        self._maybe_yield()
        return True

    def resume_task(self, task: Task) -> bool:
        """vTaskResume / xTaskResumeFromISR: returns True if it should preempt. From an ISR on
        a core whose scheduler is suspended the task goes to that core's pending-ready list."""
        if task.state != SUSPENDED:
            return False
        self._n_active += 1
        isr = self._isr_core
        if isr is not None and isr.sched_suspended:
            task.state = BLOCKED
            task.wait_obj = None
            task.wait_reason = "pending_ready"
            task.forever = False
            task.wake_gen += 1
            isr.pended_ready.append((task, task.wake_gen, None))
            return False
        self._make_ready(task)
        self._maybe_yield()
        return True

    def set_priority(self, task: Task, prio: int) -> None:
        """Change the effective priority, moving the task and applying preemption."""
        self._set_prio(task, prio)
        self._maybe_yield()

    def _set_prio(self, task: Task, prio: int) -> None:
        """Change the effective priority and request what preemption it causes, without yielding
        the caller: inside an API call the yield waits for the call's end, as in FreeRTOS (one
        critical section; the caller's own core only gets ``yield_pending``)."""
        if task.prio == prio:
            return
        st = task.state
        if st in (READY, RUNNING):
            self._remove_ready(task)
            task.prio = prio
            self._add_ready(task)
        else:
            task.prio = prio
            return
        if st == READY:
            self._preempt_for(task)
        else:
            core = self.cores[task.core]
            if self._best_ready_prio(core.id) > prio:
                self._yield_core(core)
            self._check_rr(core)
