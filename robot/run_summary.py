"""A light monitor for the end-of-run summary: task activations, overruns, mutex holds.

It records only what ``bugbot-emu run`` prints (far less than the trace recorder), so the main
job keeps its speed with tracing off. A task that changes what it does marks each phase with
``markers.instant(PHASE_MARKER, phase=label)`` (odom: its IMU init and bias calibration, then
its periodic loop); the summary then gives one row per phase, each with its own rate (over the
phase's own duration), period percentiles, overruns and CPU share.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from emu.hooks import Monitor
from emu.trace.stats import percentile

#: blocking reasons that are waits inside an activation (I/O and lock waits), not its start
IO_REASONS = frozenset({"io", "i2c", "wire", "bus", "take"})
#: the marker name port code uses to start a phase of the calling task
PHASE_MARKER = "phase"


@dataclass
class TaskStats:
    """Per task: when it was activated (made ready from blocked) and its overruns."""

    name: str
    core: int | None
    prio: int
    activations: list[int] = field(default_factory=list)
    overruns: int = 0
    cpu_ns: int = 0
    phases: list[tuple[int, str]] = field(default_factory=list)  # (start ns, label)
    overrun_ns: list[int] = field(default_factory=list)
    phase_cpu_ns: list[int] = field(default_factory=list)  # per phase, once phases are marked

    def add_cpu(self, ns: int) -> None:
        """CPU time of one run slice, counted in the phase it ended in."""
        self.cpu_ns += ns
        if self.phase_cpu_ns:
            self.phase_cpu_ns[-1] += ns


@dataclass
class HoldStats:
    """Per mutex: each holder's longest hold and the number of contended takes."""

    name: str
    longest: dict[str, int] = field(default_factory=dict)
    total: dict[str, int] = field(default_factory=dict)
    takes: int = 0
    timeouts: int = 0


class RunSummary(Monitor):
    """Collects the figures of the run summary."""

    def __init__(self, mutex_names: tuple[str, ...] = ("g_i2cMutex",)) -> None:
        self.tasks: dict[int, TaskStats] = {}
        self.mutex_names = mutex_names
        self.holds: dict[str, HoldStats] = {}
        self._held_since: dict[tuple[int, int], int] = {}
        self._run_since: dict[int, int] = {}
        self._blocked_on: dict[int, str | None] = {}

    def task_create(self, t_ns: int, task: Any, parent: Any) -> None:
        self.tasks[task.id] = TaskStats(task.name, task.affinity, task.base_prio)

    def task_state(self, t_ns: int, task: Any, state: str, reason: str | None, obj: Any) -> None:
        if state == "blocked":
            self._blocked_on[task.id] = reason
        elif state == "ready" and task.id in self.tasks:
            # an activation is a wake from a delay or an RTOS object, not the end of an I/O wait
            if self._blocked_on.pop(task.id, None) not in IO_REASONS:
                self.tasks[task.id].activations.append(t_ns)

    def switch(self, t_ns: int, core: int, prev: Any, nxt: Any) -> None:
        since = self._run_since.pop(core, None)
        if since is not None and prev is not None and prev.id in self.tasks:
            self.tasks[prev.id].add_cpu(t_ns - since)
        if nxt is not None and not nxt.is_idle:
            self._run_since[core] = t_ns

    def io_wait(self, t_ns: int, wake_ns: int, core: int, task: Any, idle: Any, reason: str,
                obj: Any) -> None:
        """The four events of an I/O wait on the kernel's fast path, in one call."""
        st = self.tasks.get(task.id)
        since = self._run_since.pop(core, None)
        if st is not None:
            if since is not None:
                st.add_cpu(t_ns - since)
            if reason not in IO_REASONS:
                st.activations.append(wake_ns)
        self._blocked_on.pop(task.id, None)
        self._run_since[core] = wake_ns

    def event(self, t_ns: int, actor: Any, kind: str, fields: dict[str, Any]) -> None:
        if actor is None or actor.id not in self.tasks:
            return
        if kind == "overrun":
            st = self.tasks[actor.id]
            st.overruns += 1
            st.overrun_ns.append(t_ns)
        elif kind == "marker" and fields.get("name") == PHASE_MARKER:
            st = self.tasks[actor.id]
            st.phases.append((t_ns, str(fields.get("phase", "?"))))
            st.phase_cpu_ns.append(0)

    def api(self, t_ns: int, actor: Any, op: str, obj: Any, ok: bool, value: Any) -> None:
        name = getattr(obj, "name", None)
        if name not in self.mutex_names or actor is None:
            return
        h = self.holds.get(name)
        if h is None:
            h = self.holds[name] = HoldStats(name)
        key = (id(obj), actor.id)
        if op == "take" and ok:
            h.takes += 1
            self._held_since[key] = t_ns
        elif op == "timeout" or (op == "take" and not ok):
            h.timeouts += 1
        elif op == "give" and ok:
            since = self._held_since.pop(key, None)
            if since is not None:
                dur = t_ns - since
                h.longest[actor.name] = max(h.longest.get(actor.name, 0), dur)
                h.total[actor.name] = h.total.get(actor.name, 0) + dur

    def task_rows(self, duration_ns: int) -> list[dict[str, Any]]:
        """One row per task (per phase for a task that marks phases): rate, period p50/p99/max,
        jitter, overruns, CPU share; ``phase`` is "-" for a task without phases."""
        rows = []
        for st in self.tasks.values():
            if not st.phases:
                rows.append(_row(st.name, "-", st, st.activations, 0, duration_ns,
                                 st.overruns, st.cpu_ns, duration_ns))
                continue
            starts = [t for t, _ in st.phases]
            for i, (t0, label) in enumerate(st.phases):
                lo = 0 if i == 0 else t0  # activations before the first mark go to it
                hi = starts[i + 1] if i + 1 < len(starts) else None
                acts = [a for a in st.activations if a >= lo and (hi is None or a < hi)]
                end = duration_ns if hi is None else hi
                overruns = sum(1 for t in st.overrun_ns if t >= lo and (hi is None or t < hi))
                cpu = st.phase_cpu_ns[i] + (st.cpu_ns - sum(st.phase_cpu_ns) if i == 0 else 0)
                rows.append(_row(st.name, label, st, acts, t0, end, overruns, cpu, duration_ns))
        return rows

    def phase_starts(self, task: str) -> list[tuple[int, str]]:
        """The phases a task marked, as (start ns, label)."""
        for st in self.tasks.values():
            if st.name == task:
                return list(st.phases)
        return []


def _row(name: str, phase: str, st: TaskStats, acts: list[int], t0: int, t1: int,
         overruns: int, cpu_ns: int, duration_ns: int) -> dict[str, Any]:
    """One summary row over [t0, t1)."""
    gaps = sorted(b - a for a, b in zip(acts, acts[1:], strict=False))
    p50 = percentile(gaps, 50) if gaps else 0
    p99 = percentile(gaps, 99) if gaps else 0
    span = t1 - t0
    return {
        "task": name, "phase": phase, "core": "-" if st.core is None else st.core,
        "prio": st.prio, "activations": len(acts), "from_ms": t0 / 1e6, "to_ms": t1 / 1e6,
        "rate_hz": len(acts) / (span / 1e9) if span > 0 else 0.0,
        "period_p50_ms": p50 / 1e6, "period_p99_ms": p99 / 1e6,
        "period_max_ms": (gaps[-1] if gaps else 0) / 1e6,
        "jitter_ms": (p99 - p50) / 1e6,
        "overruns": overruns, "cpu_pct": 100.0 * cpu_ns / span if span > 0 else 0.0,
    }
