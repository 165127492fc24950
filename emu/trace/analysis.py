"""Timing analysis of a trace: per task, core, lock, queue, bus, critical section and marker.

Definitions (all times exact virtual ns):

- **job**: a task's activation (it becomes ready after being blocked, suspended or created) up
  to its completion. A *periodic* task (one that blocks in ``xTaskDelayUntil`` or overruns it)
  completes a job when it blocks in ``xTaskDelayUntil``; blocking on anything else inside the
  job is part of it. Other tasks complete a job whenever they block. An ``overrun`` (the
  kernel's ``xTaskDelayUntil`` returned pdFALSE) completes the job late and releases the next
  one at its nominal wake tick, in the past.
- **release** r, **start** s (first run after r), **finish** f; **response** = f - r,
  **latency** = s - r, **execution** = CPU time between r and f.
- **period** = s(i) - s(i-1) between consecutive job starts; **nominal period** = the expected
  period given for the task, else the median period; **jitter** = |period - nominal|.
- **deadline miss**: a job that ended in an overrun, or (with an expected period P) one whose
  response exceeds P; **late activation** (with P): a period longer than P + tolerance.
- **CPU load**: the share of time a core runs a task other than its idle task (spinning on a
  lock and busy-waits count as busy).
- **lock wait**: from a task's first block on a take to the take that succeeds (or fails on
  timeout); a portMUX's wait is its spin time. **hold**: a mutex from the take that makes the
  task its holder to the give that releases it (recursion counted once); a portMUX from the
  outermost enter to the matching exit on that core.
- **interrupts off**: per core, from the outermost ``portENTER_CRITICAL`` call (its spin
  included) to the exit that ends the nesting.
- **plot window** (``plot_window``): the stretch the timeline plot shows, ``span`` if given,
  else the busiest 20 ms after boot (:mod:`emu.trace.window` gives the rule).

Percentiles are nearest-rank (:mod:`emu.trace.stats`).
"""

from __future__ import annotations

import json
from array import array
from typing import Any

from emu.trace import format as F
from emu.trace.reader import Trace
from emu.trace.states import BLOCKED, DELETED, NEW, READY, RUNNING, SUSPENDED, LoadBins, Sched
from emu.trace.stats import dist
from emu.trace.window import Activity, choose, given

DELAY_REASONS = frozenset(("delay", "delay_until"))
_MUTEX = frozenset(("mutex", "recursive_mutex"))
_SEMA = frozenset(("binary", "counting", "mutex", "recursive_mutex"))
_OK_RESULTS = frozenset(("ok", "0", "True", "None"))
#: windows kept in the JSON per core (beyond that only their summary)
MAX_WINDOWS = 10_000


class _Jobs:
    """One way of cutting a task's run into jobs: the open job and the finished ones."""

    __slots__ = ("r", "s", "cpu0", "late", "rel", "start", "fin", "exe", "overrun", "starts")

    def __init__(self) -> None:
        self.r = -1  # release of the open job (-1: none)
        self.s = -1
        self.cpu0 = 0
        self.rel, self.start, self.fin, self.exe = array("q"), array("q"), array("q"), array("q")
        self.overrun = array("b")
        self.starts = array("q")  # every job start, also of an unfinished last job

    def release(self, t: int, cpu: int) -> None:
        if self.r < 0:
            self.r, self.s, self.cpu0 = t, -1, cpu

    def run(self, t: int) -> None:
        if self.r >= 0 and self.s < 0:
            self.s = t
            self.starts.append(t)

    def finish(self, t: int, cpu: int, overrun: bool = False) -> None:
        if self.r < 0:
            return
        self.rel.append(self.r)
        self.start.append(self.s if self.s >= 0 else t)
        self.fin.append(t)
        self.exe.append(cpu - self.cpu0)
        self.overrun.append(1 if overrun else 0)
        self.r = -1

    @property
    def count(self) -> int:
        return len(self.rel) + (1 if self.r >= 0 else 0)


class _Task:
    """Per-task accumulators."""

    __slots__ = ("cpu", "run_since", "ready_since", "blocked_since", "fine", "per",
                 "periodic", "longest_block", "longest_wait", "blocked_ns", "max_ready",
                 "preempted", "block_reason", "block_obj", "span_cpu")

    def __init__(self) -> None:
        self.cpu = 0
        self.run_since = -1
        self.ready_since = -1
        self.blocked_since = -1
        self.fine, self.per = _Jobs(), _Jobs()
        self.periodic = False
        self.longest_block: tuple[int, int, int, int] | None = None  # ns, reason, obj, at
        self.longest_wait: tuple[int, int, int, int] | None = None
        self.blocked_ns = 0
        self.max_ready: tuple[int, int] | None = None  # ns, at
        self.preempted = 0
        self.block_reason = -1
        self.block_obj = -1
        self.span_cpu = 0


class _Lock:
    """Per-lock accumulators (semaphores, mutexes and portMUX spinlocks)."""

    __slots__ = ("takes", "contended", "timeouts", "failed", "waits", "holds", "depth",
                 "hold_start", "holder", "longest_hold", "longest_wait", "by_task")

    def __init__(self) -> None:
        self.takes = self.contended = self.timeouts = self.failed = 0
        self.waits, self.holds = array("q"), array("q")
        self.depth: dict[int, int] = {}  # holder key (task, or core for a portMUX) -> depth
        self.hold_start: dict[int, int] = {}
        self.holder: dict[int, int] = {}
        self.longest_hold: tuple[int, int, int] | None = None  # ns, task, at
        self.longest_wait: tuple[int, int, int] | None = None
        self.by_task: dict[int, list[int]] = {}  # task -> [holds, total, max]

    def wait(self, ns: int, task: int, at: int) -> None:
        self.waits.append(ns)
        if self.longest_wait is None or ns > self.longest_wait[0]:
            self.longest_wait = (ns, task, at)

    def acquire(self, key: int, task: int, t: int) -> None:
        d = self.depth.get(key, 0) + 1
        self.depth[key] = d
        if d == 1:
            self.hold_start[key] = t
            self.holder[key] = task

    def release(self, key: int, t: int) -> None:
        d = self.depth.get(key, 0)
        if d <= 0:
            return
        self.depth[key] = d - 1
        if d == 1:
            start = self.hold_start.pop(key)
            ns = t - start
            task = self.holder.pop(key)
            self.holds.append(ns)
            b = self.by_task.setdefault(task, [0, 0, 0])
            b[0] += 1
            b[1] += ns
            b[2] = max(b[2], ns)
            if self.longest_hold is None or ns > self.longest_hold[0]:
                self.longest_hold = (ns, task, start)


class Analysis:
    """The result: ``data`` (JSON-ready dict) and ``samples`` (raw series for the plots)."""

    def __init__(self, data: dict[str, Any], samples: dict[str, dict[str, list[int]]]) -> None:
        self.data = data
        self.samples = samples

    def to_json(self) -> str:
        """The data as indented JSON text (deterministic)."""
        return json.dumps(self.data, indent=2, ensure_ascii=False) + "\n"

    def task(self, name: str) -> dict[str, Any]:
        """The entry of the task labelled ``name``."""
        for t in self.data["tasks"]:
            if t["name"] == name:
                return t
        raise KeyError(name)

    def lock(self, name: str) -> dict[str, Any]:
        """The entry of the lock labelled ``name``."""
        for t in self.data["locks"]:
            if t["name"] == name:
                return t
        raise KeyError(name)


class Analyzer(Sched):
    """One pass over a trace computing every metric; :meth:`run` returns the :class:`Analysis`.

    ``periods``: expected period in ns per task label; ``tolerance_ns``: slack for late
    activations; ``window_ns``: CPU-load window; ``span``: (start, end) ns for a windowed load
    (and the timeline plot's window).
    """

    def __init__(self, trace: Trace, *, periods: dict[str, int] | None = None,
                 tolerance_ns: int = 0, window_ns: int = 10_000_000,
                 span: tuple[int, int] | None = None) -> None:
        super().__init__(trace)
        self.periods = dict(periods or {})
        self.tolerance_ns = tolerance_ns
        self.window_ns = window_ns
        self.span = span
        n = len(trace.tasks)
        self.tk = [_Task() for _ in range(n)]
        self.S = trace.strings
        self.O = trace.objects
        self.locks: dict[int, _Lock] = {}
        self.pending: dict[tuple[int, int], int] = {}
        self.queues: dict[int, dict[str, int]] = {}
        self.buses: dict[str, dict[str, Any]] = {}
        self.isrs: dict[tuple[int, str], int] = {}
        self.isr_depth: dict[int, int] = {}
        self.crit_depth: dict[int, int] = {}
        self.crit_since: dict[int, int] = {}
        self.crit_mux: dict[int, int] = {}
        self.irq_off: dict[int, list[Any]] = {}  # core -> [total, n, longest (ns, at, task, mux)]
        self.ranges: dict[str, array] = {}
        self.range_stack: dict[int, list[tuple[str, int]]] = {}
        self.counters: dict[str, list[float]] = {}
        self.timers: dict[int, int] = {}
        self.findings: list[dict[str, Any]] = []
        self.windows: dict[int, list[tuple[int, int, int, int]]] = {}
        self.core_busy: dict[int, int] = {}
        self.span_busy: dict[int, int] = {}
        self.core_since: dict[int, int] = {}
        self.loads = LoadBins(window_ns, self._window)
        self.activity = Activity()
        self.last_create: int | None = None
        self.t0: int | None = None
        self.now = 0
        self.n_events = 0
        self.boots = 0

    # ---------------------------------------------------------------- task states

    def _overlap(self, a: int, b: int) -> int:
        if self.span is None:
            return 0
        lo, hi = max(a, self.span[0]), min(b, self.span[1])
        return max(0, hi - lo)

    def changed(self, t: int, task: int, old: int, new: int) -> None:
        k = self.tk[task]
        if old == RUNNING:
            k.cpu += t - k.run_since
            k.span_cpu += self._overlap(k.run_since, t)
            k.run_since = -1
            if new == READY:
                k.preempted += 1
        elif old == READY and k.ready_since >= 0:
            ns = t - k.ready_since
            if new == RUNNING and (k.max_ready is None or ns > k.max_ready[0]):
                k.max_ready = (ns, k.ready_since)
            k.ready_since = -1
        elif old == BLOCKED and k.blocked_since >= 0:
            ns = t - k.blocked_since
            k.blocked_ns += ns
            rec = (ns, k.block_reason, k.block_obj, k.blocked_since)
            if k.longest_block is None or ns > k.longest_block[0]:
                k.longest_block = rec
            on_object = k.block_reason < 0 or self.S[k.block_reason] not in DELAY_REASONS
            if on_object and (k.longest_wait is None or ns > k.longest_wait[0]):
                k.longest_wait = rec
            k.blocked_since = -1
        if new == RUNNING:
            k.run_since = t
            k.fine.run(t)
            k.per.run(t)
        elif new == READY:
            k.ready_since = t
            if old in (NEW, BLOCKED, SUSPENDED):
                k.fine.release(t, k.cpu)
                k.per.release(t, k.cpu)
        elif new == BLOCKED:
            k.blocked_since = t
            k.block_reason = self.reason[task]
            k.block_obj = self.wobj[task]
            reason = self.S[k.block_reason] if k.block_reason >= 0 else ""
            k.fine.finish(t, k.cpu)
            if reason == "delay_until":
                k.periodic = True
                k.per.finish(t, k.cpu)
            if reason == "take" and k.block_obj >= 0:
                self.pending.setdefault((task, k.block_obj), t)
        elif new in (SUSPENDED, DELETED):
            k.fine.finish(t, k.cpu)
            if new == DELETED:
                k.per.finish(t, k.cpu)

    def core_changed(self, t: int, core: int, old: int, new: int) -> None:
        busy = new >= 0 and not self.idle[new]
        since = self.core_since.get(core, -1)
        if since >= 0 and not busy:
            self.core_busy[core] = self.core_busy.get(core, 0) + t - since
            self.span_busy[core] = self.span_busy.get(core, 0) + self._overlap(since, t)
            self.core_since[core] = -1
        elif busy and since < 0:
            self.core_since[core] = t
        if busy:
            self.activity.run(t)
        self.core_busy.setdefault(core, 0)
        self.loads.set(t, core, busy)

    def _window(self, core: int, start: int, width: int, busy: int, count: int) -> None:
        self.windows.setdefault(core, []).append((start, width, busy, count))

    # ---------------------------------------------------------------- records

    def _lock(self, obj: int) -> _Lock:
        lk = self.locks.get(obj)
        if lk is None:
            lk = self.locks[obj] = _Lock()
        return lk

    def _api(self, ev: tuple) -> None:
        _, t, actor, op, obj, ok, value = ev
        if obj < 0:
            return
        kind = self.O[obj].kind
        opname = self.S[op]
        if kind in _SEMA:
            if opname == "take":
                lk = self._lock(obj)
                t0 = self.pending.pop((actor, obj), None)
                if ok:
                    lk.takes += 1
                    if t0 is not None:
                        lk.contended += 1
                        lk.wait(t - t0, actor, t0)
                    if kind in _MUTEX:
                        lk.acquire(actor, actor, t)
                elif t0 is not None:
                    lk.timeouts += 1
                    lk.wait(t - t0, actor, t0)
                else:
                    lk.failed += 1
            elif opname == "give" and ok and kind in _MUTEX:
                self._lock(obj).release(actor, t)
        elif kind == "queue":
            q = self.queues.get(obj)
            if q is None:
                q = self.queues[obj] = {"sends": 0, "send_fails": 0, "receives": 0,
                                        "receive_fails": 0, "peeks": 0, "overwrites": 0,
                                        "max_depth": 0}
            if opname == "send":
                q["sends" if ok else "send_fails"] += 1
            elif opname == "receive":
                q["receives" if ok else "receive_fails"] += 1
            elif opname == "peek":
                q["peeks"] += 1
            elif opname == "overwrite":
                q["overwrites"] += 1
                return
            if opname in ("send", "receive", "peek") and value != F.NONE:
                q["max_depth"] = max(q["max_depth"], value)
        elif opname == "timer_fire":
            self.timers[obj] = self.timers.get(obj, 0) + 1

    def _crit(self, ev: tuple) -> None:
        _, t, core, mux, enter, spin = ev
        lk = self._lock(mux)
        d = self.crit_depth.get(core, 0)
        if enter:
            lk.takes += 1
            run = self.running[core] if core < len(self.running) else -1
            holder = run if not self.isr_depth.get(core) else -2 - core
            if spin:
                lk.contended += 1
                lk.wait(spin, holder, t - spin)
            lk.acquire(core, holder, t)
            if d == 0:
                self.crit_since[core] = t - spin
                self.crit_mux[core] = mux
            self.crit_depth[core] = d + 1
        else:
            lk.release(core, t)
            if d > 0:
                self.crit_depth[core] = d - 1
                if d == 1:
                    start = self.crit_since.pop(core)
                    ns = t - start
                    rec = self.irq_off.setdefault(core, [0, 0, None])
                    rec[0] += ns
                    rec[1] += 1
                    if rec[2] is None or ns > rec[2][0]:
                        run = self.running[core] if core < len(self.running) else -1
                        rec[2] = (ns, start, run, self.crit_mux.pop(core, mux))

    def _isr(self, ev: tuple) -> None:
        _, t, core, name, enter = ev
        d = self.isr_depth.get(core, 0)
        if enter:
            self.isr_depth[core] = d + 1
            key = (core, self.S[name])
            self.isrs[key] = self.isrs.get(key, 0) + 1
        else:
            self.isr_depth[core] = max(0, d - 1)

    def _event(self, ev: tuple) -> None:
        _, t, actor, kind, f = ev
        if kind == "i2c":
            self._i2c(t, actor, f)
        elif kind == "overrun" and actor >= 0:
            k = self.tk[actor]
            k.periodic = True
            wake = f.get("wake")
            ns_tick = int(self.trace.meta.get("ns_per_tick", 1_000_000))
            r = min(t, int(wake) * ns_tick) if isinstance(wake, int) else t
            for jobs in (k.per, k.fine):
                jobs.finish(t, k.cpu + (t - k.run_since if k.run_since >= 0 else 0), True)
                jobs.release(r, k.cpu + (t - k.run_since if k.run_since >= 0 else 0))
                jobs.run(t)
        elif kind == "range":
            name = str(f.get("name", "range"))
            st = self.range_stack.setdefault(actor, [])
            if f.get("phase") == "begin":
                st.append((name, t))
            elif any(n == name for n, _ in st):
                while st:
                    n, t0 = st.pop()
                    self.ranges.setdefault(n, array("q")).append(t - t0)
                    if n == name:
                        break
        elif kind == "counter":
            v = f.get("value")
            if isinstance(v, (int, float)):
                name = str(f.get("name", "counter"))
                c = self.counters.get(name)
                if c is None:
                    self.counters[name] = [1, v, v, v]
                else:
                    c[0] += 1
                    c[1] = min(c[1], v)
                    c[2] = max(c[2], v)
                    c[3] = v

    def _i2c(self, t: int, actor: int, f: dict[str, Any]) -> None:
        bus = str(f.get("bus", "i2c"))
        b = self.buses.get(bus)
        if b is None:
            b = self.buses[bus] = {"transactions": 0, "bytes": 0, "busy_ns": 0, "errors": 0,
                                   "longest": None, "by_addr": {}, "ahead": []}
        dur = int(f.get("dur_ns", 0))
        start = int(f.get("start_ns", t))
        self.activity.transaction(start)
        ahead = [se for se in b["ahead"] if se[1] > t]  # transactions not over yet
        ahead.append((start, start + dur))
        b["ahead"] = ahead
        nbytes = f.get("nbytes", 0)
        b["transactions"] += 1
        b["bytes"] += nbytes if isinstance(nbytes, int) else 0
        b["busy_ns"] += dur
        result = f.get("result", "ok")
        if str(result) not in _OK_RESULTS:
            b["errors"] += 1
        addr = f.get("addr")
        akey = f"0x{addr:02X}" if isinstance(addr, int) else str(addr)
        a = b["by_addr"].setdefault(akey, {"transactions": 0, "busy_ns": 0, "errors": 0})
        a["transactions"] += 1
        a["busy_ns"] += dur
        if str(result) not in _OK_RESULTS:
            a["errors"] += 1
        if b["longest"] is None or dur > b["longest"]["dur_ns"]:
            b["longest"] = {"dur_ns": dur, "addr": akey, "rw": f.get("rw"), "nbytes": nbytes,
                            "start_ns": start, "result": result,
                            "task": self.trace.task_label(actor)}

    def _finding(self, ev: tuple) -> None:
        _, t, kind, msg, task, core, sev = ev
        s = self.trace.s
        self.findings.append({"kind": s(kind), "t_ns": t, "task": s(task),
                              "core": core if core >= 0 else None, "severity": s(sev),
                              "message": (s(msg) or "").split("\n", 1)[0]})

    # ---------------------------------------------------------------- driver

    def run(self) -> Analysis:
        """Read every record and build the :class:`Analysis`."""
        sched = {F.SWITCH, F.STATE, F.DELETE, F.WAKE}
        handlers = {F.API: self._api, F.CRIT: self._crit, F.ISR: self._isr,
                    F.EVENT: self._event, F.FINDING: self._finding}
        try:
            self.n_events = self._replay_events(sched, handlers)
            return self._finish()
        except (IndexError, KeyError, TypeError, ValueError) as e:
            raise F.TraceError(f"damaged trace: a record refers to a task, object or string "
                               f"its tables do not have ({type(e).__name__}: {e})") from e

    def _replay_events(self, sched: set[int], handlers: dict[int, Any]) -> int:
        """Feed every record to the state machines; the number of records."""
        feed = self.feed
        n = 0
        for ev in self.trace.events():
            n += 1
            code, t = ev[0], ev[1]
            if t > self.now:
                self.now = t
            if code in sched:
                feed(ev)
            elif code == F.START:
                if self.t0 is None:
                    self.t0 = t
                    self.loads.origin = t
                self.boots = max(self.boots, ev[2] + 1)
                for lk in self.locks.values():  # a reboot drops every hold
                    lk.depth.clear()
                    lk.hold_start.clear()
                    lk.holder.clear()
                self.pending.clear()
                self.crit_depth.clear()
                self.isr_depth.clear()
                feed(ev)
            elif code == F.CREATE:
                self.last_create = t
            else:
                h = handlers.get(code)
                if h is not None:
                    h(ev)
        return n

    def _finish(self) -> Analysis:
        """Close what is open at the end of the run and compute the results."""
        end = max(self.trace.end_ns, self.now)
        for task, st in enumerate(self.state):  # close what is open at the end of the run
            if st == RUNNING:
                k = self.tk[task]
                k.cpu += end - k.run_since
                k.span_cpu += self._overlap(k.run_since, end)
                k.run_since = end
        for core, since in self.core_since.items():
            if since >= 0:
                self.core_busy[core] += end - since
                self.span_busy[core] = self.span_busy.get(core, 0) + self._overlap(since, end)
        self.loads.finish(end)
        return self._result(self.t0 or 0, end)

    # ---------------------------------------------------------------- results

    def _result(self, t0: int, end: int) -> Analysis:
        dur = max(1, end - t0)
        samples: dict[str, dict[str, list[int]]] = {"jitter": {}, "response": {},
                                                    "period": {}, "lock_wait": {}}
        tasks = []
        for i, info in enumerate(self.trace.tasks):
            if info.is_idle or info.is_isr:
                continue
            tasks.append(self._task_result(i, dur, samples))
        cores = []
        for core in sorted(self.core_busy):
            cores.append(self._core_result(core, dur))
        locks = []
        for obj in sorted(self.locks):
            locks.append(self._lock_result(obj, samples))
        data: dict[str, Any] = {
            "run": {"start_ns": t0, "end_ns": end, "duration_ns": end - t0,
                    "events": self.n_events, "boots": max(1, self.boots),
                    "meta": self.trace.meta},
            "tasks": tasks,
            "cores": cores,
            "locks": locks,
            "queues": [dict(name=self.trace.object_label(o), **q)
                       for o, q in sorted(self.queues.items())],
            "buses": [self._bus_result(name, b, dur, end) for name, b in self.buses.items()],
            "critical_sections": self._crit_result(),
            "isrs": [{"core": c, "name": n, "count": v} for (c, n), v in self.isrs.items()],
            "timers": [{"name": self.trace.object_label(o), "fires": v}
                       for o, v in sorted(self.timers.items())],
            "ranges": [dict(name=n, **(dist(v) or {})) for n, v in self.ranges.items()],
            "counters": [{"name": n, "samples": c[0], "min": c[1], "max": c[2], "last": c[3]}
                         for n, c in self.counters.items()],
            "findings": self.findings,
            "plot_window": given(*self.span) if self.span is not None else
            choose(self.activity, t0, end, self.last_create),
        }
        if self.span is not None:
            a, b = self.span
            w = max(1, min(b, end) - max(a, t0))
            data["window"] = {
                "start_ns": a, "end_ns": b,
                "cores": [{"core": c, "load_pct": round(100.0 * self.span_busy.get(c, 0) / w, 3)}
                          for c in sorted(self.core_busy)],
                "tasks": [{"name": self.trace.task_label(i), "cpu_ns": self.tk[i].span_cpu}
                          for i, info in enumerate(self.trace.tasks)
                          if not (info.is_idle or info.is_isr) and self.tk[i].span_cpu]}
        return Analysis(data, samples)

    def _task_result(self, i: int, dur: int, samples: dict[str, dict[str, list[int]]]
                     ) -> dict[str, Any]:
        info = self.trace.tasks[i]
        label = self.trace.task_label(i)
        k = self.tk[i]
        jobs = k.per if k.periodic else k.fine
        rel, st, fin, exe, ovr = jobs.rel, jobs.start, jobs.fin, jobs.exe, jobs.overrun
        response = [f - r for f, r in zip(fin, rel, strict=True)]
        latency = [s - r for s, r in zip(st, rel, strict=True)]
        starts = jobs.starts
        periods = [starts[j] - starts[j - 1] for j in range(1, len(starts))]
        expected = self.periods.get(label, self.periods.get(info.name))
        pd = dist(periods)
        nominal = expected if expected is not None else (pd["p50"] if pd else None)
        jitter = [abs(p - nominal) for p in periods] if nominal is not None else []
        misses = sum(ovr)
        late = 0
        if expected is not None:
            misses += sum(1 for r, o in zip(response, ovr, strict=True) if not o and r > expected)
            late = sum(1 for p in periods if p > expected + self.tolerance_ns)
        samples["jitter"][label] = jitter
        samples["response"][label] = response
        samples["period"][label] = periods
        S, O = self.trace.s, self.trace.object_label
        lb, lw = k.longest_block, k.longest_wait
        return {
            "name": label, "prio": info.prio, "affinity": info.affinity,
            "periodic": k.periodic, "cpu_ns": k.cpu, "cpu_pct": round(100.0 * k.cpu / dur, 3),
            "activations": jobs.count, "jobs": len(rel), "preemptions": k.preempted,
            "period": pd, "nominal_period_ns": nominal, "expected_period_ns": expected,
            "jitter": dist(jitter), "latency": dist(latency), "response": dist(response),
            "execution": dist(exe), "deadline_misses": misses, "overruns": sum(ovr),
            "late_activations": late if expected is not None else None,
            "blocked_ns": k.blocked_ns,
            "longest_blocked": None if lb is None else {
                "ns": lb[0], "reason": S(lb[1]), "object": O(lb[2]) if lb[2] >= 0 else None,
                "at_ns": lb[3]},
            "longest_wait": None if lw is None else {
                "ns": lw[0], "reason": S(lw[1]), "object": O(lw[2]) if lw[2] >= 0 else None,
                "at_ns": lw[3]},
            "longest_ready": None if k.max_ready is None else {
                "ns": k.max_ready[0], "at_ns": k.max_ready[1]},
        }

    def _core_result(self, core: int, dur: int) -> dict[str, Any]:
        wins = self.windows.get(core, [])
        loads: list[float] = []
        for _start, width, busy, count in wins:
            v = round(100.0 * busy / width, 3)
            loads.extend([v] * min(count, MAX_WINDOWS + 1))
            if len(loads) > MAX_WINDOWS:
                break
        full = [round(100.0 * b / w, 3) for _s, w, b, _c in wins]
        peak = max(range(len(wins)), key=lambda j: full[j]) if wins else None
        out: dict[str, Any] = {
            "core": core, "busy_ns": self.core_busy[core],
            "load_pct": round(100.0 * self.core_busy[core] / dur, 3),
            "window_ns": self.window_ns,
            "window_load_pct": {"min": min(full) if full else None,
                                "max": full[peak] if peak is not None else None,
                                "max_at_ns": wins[peak][0] if peak is not None else None},
        }
        if len(loads) <= MAX_WINDOWS:
            out["windows_pct"] = loads
        return out

    def _holder(self, task: int) -> str:
        if task <= -2:
            return f"ISR{-2 - task}"
        return self.trace.task_label(task)

    def _lock_result(self, obj: int, samples: dict[str, dict[str, list[int]]]) -> dict[str, Any]:
        lk = self.locks[obj]
        kind = self.O[obj].kind
        label = self.trace.object_label(obj)
        samples["lock_wait"][label] = list(lk.waits)
        holds = kind in _MUTEX or kind == "portmux"
        lh, lw = lk.longest_hold, lk.longest_wait
        return {
            "name": label, "kind": kind, "takes": lk.takes, "contended": lk.contended,
            "timeouts": lk.timeouts, "failed": lk.failed,
            "wait": dist(lk.waits), "hold": dist(lk.holds) if holds else None,
            "longest_hold": None if lh is None else {"ns": lh[0], "task": self._holder(lh[1]),
                                                     "at_ns": lh[2]},
            "longest_wait": None if lw is None else {"ns": lw[0], "task": self._holder(lw[1]),
                                                     "at_ns": lw[2]},
            "holders": [{"task": self._holder(t), "holds": v[0], "hold_ns": v[1], "max_ns": v[2]}
                        for t, v in lk.by_task.items()] if holds else [],
            "held_at_end": sum(1 for d in lk.depth.values() if d > 0),
        }

    @staticmethod
    def _bus_result(name: str, b: dict[str, Any], dur: int, end: int) -> dict[str, Any]:
        busy = b["busy_ns"] - sum(e - max(s, end) for s, e in b["ahead"] if e > end)
        return {"name": name, "transactions": b["transactions"], "bytes": b["bytes"],
                "busy_ns": busy, "utilization_pct": round(100.0 * busy / dur, 3),
                "errors": b["errors"], "longest": b["longest"], "by_addr": b["by_addr"]}

    def _crit_result(self) -> dict[str, Any]:
        best = None
        for obj, lk in self.locks.items():
            if self.O[obj].kind == "portmux" and lk.longest_hold is not None:
                if best is None or lk.longest_hold[0] > best[0]:
                    best = (lk.longest_hold[0], obj, lk.longest_hold[1], lk.longest_hold[2])
        cores = []
        for core in sorted(self.irq_off):
            total, n, lg = self.irq_off[core]
            cores.append({"core": core, "sections": n, "total_ns": total,
                          "longest": None if lg is None else {
                              "ns": lg[0], "at_ns": lg[1], "task": self._holder(lg[2]),
                              "mux": self.trace.object_label(lg[3])}})
        return {
            "longest": None if best is None else {
                "ns": best[0], "mux": self.trace.object_label(best[1]),
                "task": self._holder(best[2]), "at_ns": best[3]},
            "interrupts_off": cores,
        }


def analyze(trace: Trace, *, periods: dict[str, int] | None = None, tolerance_ns: int = 0,
            window_ns: int = 10_000_000, span: tuple[int, int] | None = None) -> Analysis:
    """Analyse a trace (see the module docstring for the definitions)."""
    return Analyzer(trace, periods=periods, tolerance_ns=tolerance_ns, window_ns=window_ns,
                    span=span).run()
