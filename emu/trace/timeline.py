"""The trace as tracks of slices, instants, counters and flows, in time order, for the exporters.

:meth:`Timeline.items` turns the records into a stream of items that every exporter maps to
its format:

    (TRACK, track, group, name, kind, key, rank)   once, before the track's first item
    (BEGIN, t, track, name, args, flows_in)         a slice opens (flows_in: flow ids ending here)
    (END, t, track)                                 the innermost open slice of the track closes
    (INSTANT, t, track, name, args, flows_out)      a point event (flows_out: flow ids from here)
    (COUNTER, t, track, value)                      a counter takes a value

Slices on one track nest properly; a task's non-running state or an interrupts-off section
that lasts zero time is dropped (running slices are kept: Python code takes no virtual time,
so a task that wakes, works and blocks at one instant still shows). Items come out
in time order through a reorder buffer one load window deep, which lets bus transactions (reported
when issued, with their future start) and load windows be placed at their true times.
"""

from __future__ import annotations

import heapq
from collections.abc import Iterator
from typing import Any

from emu.trace import format as F
from emu.trace.reader import Trace
from emu.trace.states import BLOCKED, DELETED, NEW, READY, RUNNING, SUSPENDED, LoadBins, Sched

TRACK, BEGIN, END, INSTANT, COUNTER = range(5)

#: (group key, title) in display order
GROUPS: tuple[tuple[str, str], ...] = (
    ("cores", "Cores (running task)"),
    ("load", "CPU load"),
    ("tasks", "Tasks (state)"),
    ("irq", "Interrupts and critical sections"),
    ("locks", "Mutexes (holder)"),
    ("sync", "Queues, semaphores, event groups"),
    ("buses", "Buses"),
    ("signals", "Device signals"),
    ("counters", "User counters"),
    ("events", "Device events"),
    ("log", "Serial and findings"),
)
GROUP_RANK: dict[str, int] = {g: i for i, (g, _) in enumerate(GROUPS)}

STATE_LABELS: dict[int, str] = {RUNNING: "Running", READY: "Ready", BLOCKED: "Blocked",
                                SUSPENDED: "Suspended"}

#: API ops whose value is a queue's depth / a semaphore's count / an event group's bits
_DEPTH_OPS = frozenset(("send", "receive", "peek", "timeout"))
_COUNT_OPS = frozenset(("take", "give", "timeout"))
_BITS_OPS = frozenset(("evt_set", "evt_clear"))
_MUTEX = frozenset(("mutex", "recursive_mutex"))
_SEMA = frozenset(("binary", "counting"))
_OK_RESULTS = frozenset(("ok", "0", "True", "None"))


def signals_of(kind: str, fields: dict[str, Any]) -> list[tuple[str, float]]:
    """The device signal values an event reports: ``signal`` (name, value), the PCA9685's
    ``pwm`` (chip, ch, duty) and the motor driver's ``motor`` (duties)."""
    if kind == "signal":
        v = fields.get("value")
        return [(str(fields.get("name", "signal")), v)] if _number(v) else []
    if kind == "pwm":
        v = fields.get("duty")
        return [(f"{fields.get('chip', 'pwm')}.ch{fields.get('ch', '?')}", v)] if _number(v) \
            else []
    if kind == "motor":
        duties = fields.get("duties")
        if isinstance(duties, (list, tuple)):
            return [(f"motor[{i}]", d) for i, d in enumerate(duties) if _number(d)]
    return []


def _number(v: Any) -> bool:
    return isinstance(v, (int, float))


SIGNAL_KINDS = frozenset(("signal", "pwm", "motor"))


class Timeline(Sched):
    """Builds the track items of a trace; ``load_bin_ns`` is the CPU-load counter window."""

    def __init__(self, trace: Trace, load_bin_ns: int = 1_000_000) -> None:
        super().__init__(trace)
        self.load_bin_ns = max(1, int(load_bin_ns))
        self._heap: list[list[Any]] = []
        self._seq = 0
        self._frontier = 0
        self._now = 0
        self._new_tracks: list[tuple] = []
        self._tracks: dict[tuple, int] = {}
        self._stack: dict[int, list[list[Any]]] = {}
        self._last_value: dict[int, Any] = {}
        self._flows: dict[int, list[int]] = {}
        self._n_flows = 0
        self._prio = [t.prio for t in trace.tasks]
        self._crit_depth: dict[int, int] = {}
        self._mutex_depth: dict[int, int] = {}
        self._lanes: dict[str, list[int]] = {}
        self._range_names: dict[int, list[str]] = {}
        self._load = LoadBins(self.load_bin_ns, self._emit_load)
        S, O = trace.strings, trace.objects
        self._S, self._O = S, O
        self._events = {"i2c": self._ev_i2c, "marker": self._ev_marker,
                        "range": self._ev_range, "counter": self._ev_counter,
                        "serial": self._ev_serial, "overrun": self._ev_overrun}

    # ---------------------------------------------------------------- output primitives

    def track(self, key: tuple, group: str, name: str, kind: str = "slice",
              rank: int = 0) -> int:
        """The id of the track ``key``, declaring it on first use."""
        tid = self._tracks.get(key)
        if tid is None:
            tid = len(self._tracks)
            self._tracks[key] = tid
            self._new_tracks.append((TRACK, tid, group, name, kind, key, rank))
        return tid

    def _push(self, t: int, item: tuple) -> list[Any]:
        self._seq += 1
        e = [t, self._seq, item]
        heapq.heappush(self._heap, e)
        return e

    def begin(self, t: int, tid: int, name: str, args: dict[str, Any] | None = None,
              flows: tuple[int, ...] = ()) -> None:
        """Open a slice on track ``tid``."""
        t = max(t, self._frontier)
        self._stack.setdefault(tid, []).append(self._push(t, (BEGIN, t, tid, name, args, flows)))

    def end(self, t: int, tid: int, drop: bool = False) -> tuple[int, ...]:
        """Close the innermost slice of ``tid``; ``drop``: discard it if it lasted no time
        (returns the flows it carried)."""
        st = self._stack.get(tid)
        if not st:
            return ()
        e = st.pop()
        item = e[2]
        if drop and e[0] >= t:  # zero length, still in the reorder buffer
            e[2] = None
            return item[5]
        self._push(max(t, e[0]), (END, max(t, e[0]), tid))
        return ()

    def instant(self, t: int, tid: int, name: str, args: dict[str, Any] | None = None,
                flows: tuple[int, ...] = ()) -> None:
        """A point event on ``tid``."""
        t = max(t, self._frontier)
        self._push(t, (INSTANT, t, tid, name, args, flows))

    def counter(self, t: int, tid: int, value: float) -> None:
        """A counter value (repeats of the same value are skipped)."""
        if self._last_value.get(tid) == value:
            return
        self._last_value[tid] = value
        t = max(t, self._frontier)
        self._push(t, (COUNTER, t, tid, value))

    def _release(self, upto: int) -> Iterator[tuple]:
        heap = self._heap
        while heap and heap[0][0] < upto:
            item = heapq.heappop(heap)[2]
            if item is not None:
                yield item

    # ---------------------------------------------------------------- tracks

    def label(self, task: int) -> str:
        return self.trace.task_label(task)

    def _task_track(self, task: int) -> int:
        tid = self._tracks.get(("task", task))
        if tid is not None:
            return tid
        info = self.trace.tasks[task]
        aff = "any core" if info.affinity < 0 else f"core {info.affinity}"
        return self.track(("task", task), "tasks", f"{self.label(task)} (prio {info.prio}, {aff})",
                          rank=2 * task)

    def _marks_track(self, actor: int) -> int:
        if actor < 0 or self.trace.tasks[actor].is_isr:
            return self.track(("marks", -1), "tasks", "Markers (ISR and kernel)", rank=1 << 30)
        return self.track(("marks", actor), "tasks", f"{self.label(actor)} markers",
                          rank=2 * actor + 1)

    def _isr_track(self, core: int) -> int:
        return self.track(("isr", core), "irq", f"Core {core} interrupts", rank=2 * core)

    def _actor_track(self, actor: int) -> int:
        if actor < 0:
            return self.track(("kernel",), "irq", "Kernel (timeouts, ticks)", rank=1 << 20)
        info = self.trace.tasks[actor]
        if info.is_isr:
            return self._isr_track(max(info.affinity, 0))
        return self._task_track(actor)

    # ---------------------------------------------------------------- task states

    def changed(self, t: int, task: int, old: int, new: int) -> None:
        info = self.trace.tasks[task]
        if info.is_idle or info.is_isr:
            return
        tid = self._task_track(task)
        if old not in (NEW, DELETED):
            dropped = self.end(t, tid, drop=old != RUNNING)
            if dropped:
                self._flows[task] = list(dropped) + self._flows.get(task, [])
        if new in (NEW, DELETED):
            return
        flows: tuple[int, ...] = ()
        args: dict[str, Any] | None = None
        name = STATE_LABELS[new]
        if new == RUNNING:
            flows = tuple(self._flows.pop(task, ()))
            args = {"core": self.on_core[task], "prio": self._prio[task]}
        elif new == BLOCKED:
            reason = self.trace.s(self.reason[task]) or "?"
            obj = self.wobj[task]
            name = f"Blocked: {reason}" + (f" {self.trace.object_label(obj)}" if obj >= 0 else "")
        self.begin(t, tid, name, args, flows)

    def core_changed(self, t: int, core: int, old: int, new: int) -> None:
        tid = self._tracks.get(("core", core))
        if tid is None:
            tid = self.track(("core", core), "cores", f"Core {core}", rank=core)
        if old >= 0 and not self.idle[old]:
            self.end(t, tid)
        busy = new >= 0 and not self.idle[new]
        if busy:
            self.begin(t, tid, self.label(new), {"prio": self._prio[new]})
        self._load.set(t, core, busy)

    def _emit_load(self, core: int, start: int, width: int, busy: int, count: int) -> None:
        tid = self.track(("load", core), "load", f"Core {core} load %", "counter", rank=core)
        self.counter(start, tid, round(100.0 * busy / width, 3))

    # ---------------------------------------------------------------- records

    def _api(self, ev: tuple) -> None:
        _, t, actor, op, obj, ok, value = ev
        opname = self._S[op]
        kind = self._O[obj].kind if obj >= 0 else ""
        label = self.trace.object_label(obj)
        if kind == "queue":
            if opname in _DEPTH_OPS and value != F.NONE:
                self.counter(t, self.track(("queue", obj), "sync", f"{label} depth", "counter",
                                           rank=obj), value)
        elif kind in _SEMA:
            if opname in _COUNT_OPS and value != F.NONE:
                self.counter(t, self.track(("sem", obj), "sync", f"{label} count", "counter",
                                           rank=obj), value)
        elif kind in _MUTEX and ok and opname in ("take", "give"):
            d = self._mutex_depth.get(obj, 0) + (1 if opname == "take" else -1)
            self._mutex_depth[obj] = max(d, 0)
            tid = self.track(("mutex", obj), "locks", label, rank=obj)
            if opname == "take" and d == 1:
                self.begin(t, tid, self.label(actor))
            elif opname == "give" and d == 0:
                self.end(t, tid)
        elif kind == "event_group" and opname in _BITS_OPS and value != F.NONE:
            self.counter(t, self.track(("bits", obj), "sync", f"{label} bits", "counter",
                                       rank=obj), value)
        if opname == "timer_fire":
            self.instant(t, self._actor_track(actor), f"Timer {label}")
        elif not ok and actor >= 0 and opname != "timeout":
            self.instant(t, self._actor_track(actor), f"{opname} failed", {"object": label})

    def _wake(self, ev: tuple) -> None:
        _, t, waker, obj, task = ev
        self._n_flows += 1
        fid = self._n_flows
        self.instant(t, self._actor_track(waker), f"Wake {self.label(task)}",
                     {"object": self.trace.object_label(obj)}, (fid,))
        self._flows.setdefault(task, []).append(fid)

    def _create(self, ev: tuple) -> None:
        _, t, task, parent = ev
        if parent < 0 or self.idle[parent]:
            return
        self._n_flows += 1
        fid = self._n_flows
        self.instant(t, self._actor_track(parent), f"Create {self.label(task)}", None, (fid,))
        self._flows.setdefault(task, []).append(fid)

    def _prio_change(self, ev: tuple) -> None:
        _, t, task, prio = ev
        self._prio[task] = prio
        self.instant(t, self._task_track(task), f"Priority {prio}")

    def _crit(self, ev: tuple) -> None:
        _, t, core, mux, enter, spin = ev
        tid = self.track(("crit", core), "irq", f"Core {core} critical sections",
                         rank=2 * core + 1)
        d = self._crit_depth.get(core, 0)
        label = self.trace.object_label(mux)
        if enter:
            if d == 0:
                run = self.running[core] if core < len(self.running) else -1
                self.begin(t - spin, tid, "Interrupts off",
                           {"mux": label, "task": self.label(run) if run >= 0 else "-"})
            if spin:
                self.begin(t - spin, tid, f"Spin {label}", {"spin_ns": spin})
                self.end(t, tid, drop=True)
            self._crit_depth[core] = d + 1
        elif d > 0:
            self._crit_depth[core] = d - 1
            if d == 1:
                self.end(t, tid, drop=True)

    def _isr(self, ev: tuple) -> None:
        _, t, core, name, enter = ev
        if enter:
            self.instant(t, self._isr_track(core), f"ISR {self._S[name]}")

    def _finding(self, ev: tuple) -> None:
        _, t, kind, msg, task, core, sev = ev
        S = self.trace.s
        tid = self.track(("findings",), "log", "Findings", rank=1)
        self.instant(t, tid, S(kind) or "finding",
                     {"message": S(msg) or "", "task": S(task) or "-", "core": core,
                      "severity": S(sev) or ""})

    def _event(self, ev: tuple) -> None:
        _, t, actor, kind, fields = ev
        h = self._events.get(kind)
        if kind in SIGNAL_KINDS:
            self._ev_signal(t, actor, fields, kind)
        elif h is not None:
            h(t, actor, fields)
        else:
            tid = self.track(("events", kind), "events", kind)
            self.instant(t, tid, kind, _plain(fields))

    def _ev_i2c(self, t: int, actor: int, f: dict[str, Any]) -> None:
        bus = str(f.get("bus", "i2c"))
        start = max(int(f.get("start_ns", t)), self._frontier)
        dur = max(0, int(f.get("dur_ns", 0)))
        lanes = self._lanes.setdefault(bus, [])
        lane = next((i for i, e in enumerate(lanes) if e <= start), len(lanes))
        if lane == len(lanes):
            lanes.append(0)
        lanes[lane] = start + dur
        tid = self.track(("bus", bus, lane), "buses",
                         bus if not lane else f"{bus} (overlap {lane})",
                         rank=len(self._lanes) * 16 + lane)
        addr, rw, result = f.get("addr"), str(f.get("rw", "?")), f.get("result", "ok")
        name = f"{rw.upper()} 0x{addr:02X}" if isinstance(addr, int) else f"{rw.upper()} {addr}"
        name += f" {f.get('nbytes', '?')}B"
        if str(result) not in _OK_RESULTS:
            name += f" {result}"
        args = _plain(f)
        args["task"] = self.label(actor)
        self.begin(start, tid, name, args)
        self.end(start + dur, tid)

    def _ev_signal(self, t: int, actor: int, f: dict[str, Any], kind: str = "signal") -> None:
        at = f.get("t_ns")
        at = at if isinstance(at, int) else t
        for name, v in signals_of(kind, f):
            self.counter(at, self.track(("signal", name), "signals", name, "counter"), float(v))

    def _ev_marker(self, t: int, actor: int, f: dict[str, Any]) -> None:
        args = _plain(f)
        self.instant(t, self._marks_track(actor), str(args.pop("name", "marker")), args or None)

    def _ev_range(self, t: int, actor: int, f: dict[str, Any]) -> None:
        tid = self._marks_track(actor)
        name = str(f.get("name", "range"))
        names = self._range_names.setdefault(tid, [])
        if f.get("phase") == "begin":
            args = {k: v for k, v in _plain(f).items() if k not in ("name", "phase")}
            names.append(name)
            self.begin(t, tid, name, args or None)
        elif name in names:
            while names:
                self.end(t, tid)
                if names.pop() == name:
                    break

    def _ev_counter(self, t: int, actor: int, f: dict[str, Any]) -> None:
        v = f.get("value")
        if isinstance(v, (int, float)):
            name = str(f.get("name", "counter"))
            self.counter(t, self.track(("ucounter", name), "counters", name, "counter"), v)

    def _ev_serial(self, t: int, actor: int, f: dict[str, Any]) -> None:
        line = str(f.get("line", ""))
        tid = self.track(("serial",), "log", "Serial", rank=0)
        self.instant(t, tid, line if len(line) <= 80 else line[:77] + "...", {"line": line})

    def _ev_overrun(self, t: int, actor: int, f: dict[str, Any]) -> None:
        self.instant(t, self._actor_track(actor), "Deadline overrun", _plain(f))

    # ---------------------------------------------------------------- driver

    def items(self) -> Iterator[tuple]:
        """Every item of the trace, tracks declared before use, times non-decreasing."""
        handlers = {F.API: self._api, F.WAKE: self._wake, F.CRIT: self._crit, F.ISR: self._isr,
                    F.EVENT: self._event, F.FINDING: self._finding, F.CREATE: self._create,
                    F.PRIO: self._prio_change}
        sched = (F.SWITCH, F.STATE, F.DELETE, F.START, F.WAKE)
        feed = self.feed
        lag = self.load_bin_ns
        new = self._new_tracks
        for ev in self.trace.events():
            code, t = ev[0], ev[1]
            if t > self._now:
                self._now = t
                self._load.advance(t)
            h = handlers.get(code)
            if h is not None:
                h(ev)
            if code in sched:
                feed(ev)
            if new:
                yield from new
                new.clear()
            frontier = self._now - lag
            if frontier > self._frontier:
                self._frontier = frontier
                yield from self._release(frontier)
        end = max(self.trace.end_ns, self._now)
        for tid, st in self._stack.items():
            while st:
                self.end(end, tid)
        self._load.finish(end)
        if new:
            yield from new
            new.clear()
        yield from self._release(1 << 62)


def _plain(fields: dict[str, Any]) -> dict[str, Any]:
    """Event fields as args (JSON-able scalars)."""
    return {k: v if isinstance(v, (int, float, str, bool)) else str(v) for k, v in fields.items()}

