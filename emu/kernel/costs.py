"""CPU cost segments: :meth:`cpu_ns` burns virtual CPU time on the caller's core (preemptible,
resumed with what is left; or a busy-wait to an absolute deadline), with a fast path that just
advances time when nothing can happen before the segment ends."""

from __future__ import annotations

from emu.errors import FreeRTOSError, TaskKilled
from emu.kernel.tcb import RUNNING, Task


class Costs:
    """Kernel mixin: CPU cost segments of the running task."""

    __slots__ = ()

    def cpu_ns(self, ns: int, deadline: bool = False) -> None:
        """Burn ``ns`` of CPU on the caller's core (preemptible; resumes with what is left).

        ``deadline=True`` makes it a busy-wait until now + ns (delayMicroseconds): time spent
        preempted counts.
        """
        if ns <= 0:
            return
        if self._dying:
            raise TaskKilled()
        if self._isr_core is not None:
            return  # ISR costs are not modelled
        t = self._cur
        if t is None:
            raise FreeRTOSError("cpu cost outside a task")
        ns = int(ns)
        cid = t.core
        end = self.now_ns + ns
        heap = self._heap
        if (not heap or heap[0][0] > end) and not self.cores[1 - cid].runnable \
                and (self._until is None or end <= self._until) \
                and not (self._stop or self._restart_pending):
            # nothing can happen before the segment ends (no event, the other core idle): the
            # core just runs it; no switch, no hash or monitor event, as on the slow path
            self.now_ns = end
            self._last_instant = end  # what the scheduler's pick at ``end`` would record
            self._same_instant = 0
            return
        core = self.cores[cid]
        t.cost_deadline = deadline
        t.cost_left = ns
        if deadline:
            t.cost_end = end
        self._start_cost(t)
        core.runnable = False
        self._switch_out()

    def _start_cost(self, t: Task) -> None:
        if t.cost_deadline:
            end = t.cost_end
            if end <= self.now_ns:
                t.cost_left = 0
                self.cores[t.core].runnable = True
                return
        else:
            end = self.now_ns + t.cost_left
            t.cost_end = end
        t.cost_gen += 1
        self._at(end, self._cost_done, t, t.cost_gen)

    def _cost_done(self, t: Task, gen: int) -> None:
        if t.cost_gen != gen or t.state != RUNNING:
            return
        t.cost_left = 0
        self.cores[t.core].runnable = True
