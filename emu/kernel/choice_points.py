"""Choice and scheduling points: where the strategy answers a nondeterministic decision
(:meth:`choose`), where it may inject a hold (a delay at a scheduling point, counted in the
task's ``hold_ns``, not firmware time), and the livelock guard that watches them.

Every kernel API call and every instrumented shared access is a scheduling point; with no
strategy and no monitor the point only counts (the plain path), so it stays cheap.
"""

from __future__ import annotations

from typing import Any

from emu.errors import StopRun


class ChoicePoints:
    """Kernel mixin: choice points, scheduling points (holds), shared accesses, livelock."""

    __slots__ = ()

    def choose(self, kind: str, n: int, task: Any = None) -> int:
        """A choice point: the strategy's answer in ``[0, n)``, logged when non-zero."""
        i = self.n_choices
        self.n_choices = i + 1
        s = self._strategy
        if s is None or n <= 1:
            return 0
        a = int(s.choose(kind, n, task, i))
        if a:
            if not 0 <= a < n:
                raise ValueError(f"strategy answered {a} to {kind} choice {i} with {n} options")
            self.choice_log.append((i, kind, a))
            self._hash = hash((self._hash, i, a))
        return a

    def sched_point(self) -> None:
        """A scheduling point (every kernel API call, every shared access)."""
        n = self.n_sched_points + 1
        self.n_sched_points = n
        if self._sp_plain:  # no strategy and nobody watching: only the livelock guard
            if not n & 1023:
                self._livelock_sample()
            return
        now = self.now_ns
        if now == self._sp_instant:
            same = self._sp_same + 1
            self._sp_same = same
            if same > self.livelock_limit:
                self._livelock()
        else:
            self._sp_instant = now
            self._sp_same = 0
        hooks = self._h.sched_point
        if hooks:
            a = self.actor
            for hook in hooks:
                hook(now, a, n)
        s = self._strategy
        if s is None or self._isr_core is not None or self._cur is None:
            return
        task = self._cur
        if self.cores[task.core].crit:
            return
        d = self.choose("delay", s.max_delay_us + 1, task)
        if d:
            task.hold_ns += d * 1000
            self.cpu_ns(d * 1000)

    def _livelock_sample(self) -> None:
        """The livelock guard of the plain path, sampled every 1024 scheduling points."""
        now = self.now_ns
        if now == self._sp_instant:
            self._sp_same += 1024
            if self._sp_same > self.livelock_limit:
                self._livelock()
        else:
            self._sp_instant = now
            self._sp_same = 0

    def _livelock(self) -> None:
        t = self.actor
        self.report("livelock", f"'{t.name if t else 'kernel'}' passed {self.livelock_limit} "
                    f"scheduling points without virtual time advancing (a busy loop with no "
                    f"delay or cost?)", severity="failure")
        raise StopRun()

    def access(self, cell: Any, write: bool, site: str) -> None:
        """An instrumented shared access: a scheduling point, reported to the monitors."""
        hooks = self._h.access
        if hooks:
            a = self.actor
            for hook in hooks:
                hook(self.now_ns, a, cell, write, site)
        elif self._sp_plain:  # sched_point's plain path, inline (accesses are the most of them)
            n = self.n_sched_points = self.n_sched_points + 1
            if not n & 1023:
                self._livelock_sample()
            return
        self.sched_point()
