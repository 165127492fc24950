"""The virtual machine: integer-nanosecond time, an event queue, two cores, tasks as greenlets.

Scheduling follows ESP-IDF's SMP FreeRTOS: each core runs the highest-priority ready task its
affinity allows; a task made ready preempts at once (the waking core first, then the other);
equal priorities round-robin at each tick; a 1 kHz tick, core 0 owning the tick count; delays
wake on tick boundaries. Python code runs in zero virtual time; time passes only in events,
cost segments (``cpu_ns``), busy-waits, and I/O waits (``block_ns``). Every nondeterministic
decision is a choice point answered by the strategy (see :mod:`emu.choice`).
"""

from __future__ import annotations

import heapq
import random
import sys
import traceback
import zlib
from collections import deque
from collections.abc import Callable, Iterable
from typing import Any

from greenlet import greenlet

from emu.choice import Strategy
from emu.errors import Finding, FreeRTOSError, StopRun, TaskKilled
from emu.hooks import HookTable
from emu.trace import format as _tf

_heappush = heapq.heappush

NS_PER_TICK = 1_000_000
configTICK_RATE_HZ = 1000
configMAX_PRIORITIES = 25
portMAX_DELAY = 0xFFFFFFFF
NUM_CORES = 2
tskNO_AFFINITY = 0x7FFFFFFF
#: Times in a row a core releasing a portMUX may take it back while the other core spins on it
#: (its next instructions re-enter before the spinner's compare-and-set lands); then the
#: spinner wins. Bounds the wait to about two critical sections, as on the chip.
SPIN_REWIN_LIMIT = 1

READY, RUNNING, BLOCKED, SUSPENDED, DELETED = "ready", "running", "blocked", "suspended", "deleted"

#: FreeRTOSConfig values that a program may change (``Kernel(freertos_config={...})``), with
#: ESP-IDF's default sdkconfig values and the range its Kconfig allows.
FREERTOS_CONFIG: dict[str, tuple[int, int, int]] = {
    "configTIMER_QUEUE_LENGTH": (10, 1, 1 << 16),  # CONFIG_FREERTOS_TIMER_QUEUE_LENGTH
    "configTIMER_TASK_PRIORITY": (1, 0, configMAX_PRIORITIES - 1),
    "configTIMER_TASK_STACK_DEPTH": (2048, 1536, 1 << 20),
    "configTASK_NOTIFICATION_ARRAY_ENTRIES": (1, 1, 32),
}


def _freertos_config(overrides: dict[str, int] | None) -> dict[str, int]:
    """ESP-IDF's defaults with ``overrides`` applied; a clear error for an unknown key or a
    value out of its Kconfig range."""
    cfg = {k: v[0] for k, v in FREERTOS_CONFIG.items()}
    for key, value in (overrides or {}).items():
        if key not in FREERTOS_CONFIG:
            raise ValueError(f"unknown FreeRTOS config {key!r} (known: "
                             f"{', '.join(sorted(FREERTOS_CONFIG))})")
        _, lo, hi = FREERTOS_CONFIG[key]
        if not isinstance(value, int) or isinstance(value, bool) or not lo <= value <= hi:
            raise ValueError(f"FreeRTOS config {key}={value!r} out of range {lo}..{hi}")
        cfg[key] = value
    return cfg

_current: Kernel | None = None
_SWITCHED: Any = object()  # a dispatch not caused by the previous task blocking

# Words the kernel writes for an inline recorder (emu.trace.recorder.Recorder, whose hook
# methods write the same ones): record codes of emu.trace.format. The inline code looks an
# object up with the recorder's ``_oget`` and registers it with ``_obj`` on a miss (``_obj``
# keys an unhashable object by identity, as the hook methods do).
_W_SWITCH, _W_BLOCKED, _W_IO_WAIT, _W_WAKE = _tf.SWITCH, _tf.W_BLOCKED, _tf.W_IO_WAIT, _tf.WAKE
_W_API, _W_API_FAIL, _W_CRIT, _W_CRIT_EXIT = _tf.API, _tf.W_API_FAIL, _tf.CRIT, _tf.W_CRIT_EXIT
_W_EVENT, _W_I2C, _W_SIGNAL, _W_RANGE = _tf.EVENT, _tf.W_I2C, _tf.W_SIGNAL, _tf.W_RANGE
_W_READY, _W_NONE, _W_NO_TASK = _tf.STATE_DISK[READY], _tf.NONE, _tf.NO_TASK


def _inline_recorder(monitors: tuple) -> Any:
    """The first monitor the kernel records for itself (``records_inline``), or None."""
    for m in monitors:
        if getattr(m, "records_inline", False):
            return m
    return None


def current_kernel() -> Kernel:
    """The kernel of the running task (or the one whose run is in progress)."""
    if _current is None:
        raise RuntimeError("no emulated kernel is running (call this from a task in Kernel.run)")
    return _current


def running_kernel() -> Kernel | None:
    """The kernel whose run is in progress, or None (cheap; for instrumentation fast paths)."""
    return _current


def caller_site(depth: int = 2) -> str:
    """``file:line`` of the frame ``depth`` levels above the caller (for reports and lockdep)."""
    f = sys._getframe(depth)
    return f"{_short(f.f_code.co_filename)}:{f.f_lineno}"


def short_path(path: str) -> str:
    """A source path shortened to the repo-relative part used in reports (``services/x.py``)."""
    return _short(path)


def _short(path: str) -> str:
    for marker in ("/services/", "/devices/", "/world/", "/emu/", "/tests/", "/bench/"):
        i = path.rfind(marker)
        if i >= 0:
            return path[i + 1:]
    return path.rsplit("/", 1)[-1]


_TIMEOUT_FN: Any = None  # Kernel._timeout (set below the class)


class Task:
    """A FreeRTOS task: its TCB fields as the kernel needs them, and its greenlet."""

    __slots__ = (
        "id", "name", "base_prio", "prio", "affinity", "state", "core", "last_core", "fn",
        "arg", "stack_bytes", "glet", "is_idle", "is_isr", "wait_obj", "wait_reason",
        "wake_result", "wake_gen", "forever", "cost_left", "cost_end", "cost_gen",
        "cost_deadline", "held", "hold_ns", "notify_value", "notify_state", "site", "caps", "extra",
        "__weakref__",
    )

    def __init__(self, tid: int, name: str, fn: Callable | None, arg: Any, stack: int,
                 prio: int, affinity: int | None, site: str) -> None:
        self.id = tid
        self.name = name
        self.base_prio = prio
        self.prio = prio
        self.affinity = affinity
        self.state = READY
        self.core: int | None = None
        self.last_core = affinity if affinity is not None else 0
        self.fn = fn
        self.arg = arg
        self.stack_bytes = stack
        self.glet: greenlet | None = None
        self.is_idle = False
        self.is_isr = False
        self.wait_obj: Any = None
        self.wait_reason: str | None = None
        self.wake_result: Any = None
        self.wake_gen = 0
        self.forever = False
        self.cost_left = 0
        self.cost_end = 0
        self.cost_gen = 0
        self.cost_deadline = False
        self.held: list[Any] = []
        self.hold_ns = 0  # exploration holds injected into this task (not firmware time)
        self.notify_value = 0
        self.notify_state = 0
        self.site = site
        self.caps = "internal"
        self.extra: dict[str, Any] = {}

    def __repr__(self) -> str:
        return f"<Task {self.name!r} prio={self.prio} {self.state}>"


class Core:
    """One CPU core: what it runs, its interrupt/critical/scheduler-suspend state."""

    __slots__ = ("id", "current", "idle", "runnable", "crit", "crit_muxes", "crit_since",
                 "sched_suspended", "yield_pending", "spin_mux", "spin_since", "tick_ev",
                 "pended_wakes", "pended_ready", "pended_isrs", "in_isr", "isr_actor",
                 "isr_glet", "spin_total_ns", "idle_since")

    def __init__(self, cid: int) -> None:
        self.id = cid
        self.current: Task = None  # type: ignore[assignment]
        self.idle: Task = None  # type: ignore[assignment]
        self.runnable = False
        self.crit = 0
        self.crit_muxes: list[Any] = []
        self.crit_since = 0
        self.sched_suspended = 0
        self.yield_pending = False
        self.spin_mux: Any = None
        self.spin_since = 0
        self.tick_ev: list | None = None
        self.pended_wakes: list[Task] = []
        #: xPendingReadyList: (task, wake_gen, obj) woken while this core's scheduler was
        #: suspended; still "blocked" (its event item linked) until xTaskResumeAll
        self.pended_ready: list[tuple] = []
        self.pended_isrs: list[tuple] = []
        self.in_isr = False
        self.isr_actor: Task = None  # type: ignore[assignment]
        self.isr_glet: Any = None  # the ISR spinning on a portMUX the other core holds
        self.spin_total_ns = 0
        self.idle_since = 0


class Handle:
    """A scheduled kernel-context callback; ``cancel()`` stops it from running."""

    __slots__ = ("ev", "kernel", "waker")

    def __init__(self, ev: list, kernel: Kernel, waker: bool) -> None:
        self.ev = ev
        self.kernel = kernel
        self.waker = waker

    def cancel(self) -> None:
        if self.ev[2] is not None:
            self.ev[2] = None
            if self.waker:
                self.kernel._n_wakers -= 1

    @property
    def pending(self) -> bool:
        return self.ev[2] is not None


class _Aborted:
    """What a blocked call gets back when xTaskAbortDelay ends its wait (false, as a timeout)."""

    __slots__ = ()

    def __bool__(self) -> bool:
        return False

    def __repr__(self) -> str:
        return "ABORTED"


ABORTED: Any = _Aborted()


class _Restart(BaseException):
    """Unwinds the task that called esp_restart."""


class Kernel:
    """A deterministic dual-core ESP-IDF FreeRTOS machine in virtual time.

    ``Kernel(seed=0, strategy=None)``; ``k.run(app_main, until_ms=None)`` starts ``app_main`` as
    the first task (ESP-IDF's main task: core 0, priority 1) and returns when virtual time reaches
    ``until_ms``, when no task is left, or at a failure. ``stop_on``: "failure" (crash, misuse,
    deadlock; the default), "finding" (any finding), or "never". ``freertos_config`` overrides
    FreeRTOSConfig values (:data:`FREERTOS_CONFIG`: ESP-IDF's defaults), kept in ``k.config``.
    """

    # Slots keep attribute and method access on CPython's fast paths (an instance with more
    # than about 30 attributes in its __dict__ loses them: method calls cost ~60 % more).
    # The __dict__ slot still takes any other attribute.
    __slots__ = (
        "_app_main", "_booted", "_cur", "_dying", "_h", "_hash", "_heap", "_isr_core",
        "_last_instant", "_main_started", "_mask", "_mon", "_n_active", "_n_alive", "_n_wakers",
        "_next_tid", "_rec", "_restart_pending", "_rngs", "_same_instant", "_sched", "_seq",
        "_sp_instant", "_sp_plain", "_sp_same", "_stop", "_strategy", "_until", "actor",
        "boot_count", "boot_ns", "boot_time_ns", "choice_log", "cores", "ended", "failed",
        "findings", "hw", "livelock_limit", "locals", "log", "log_times", "n_choices",
        "n_sched_points", "now_ns", "pins", "ready", "seed", "serial_in", "stop_on", "strategy",
        "sys", "task_return", "tasks", "tick_phase_ns", "__dict__", "__weakref__",
    )

    def __init__(self, seed: int = 0, strategy: Strategy | None = None, *,
                 monitors: Iterable[Any] = (), stop_on: str = "failure",
                 task_return: str = "abort", livelock_limit: int = 200_000,
                 boot_time_ms: float = 0.0,
                 freertos_config: dict[str, int] | None = None) -> None:
        if stop_on not in ("failure", "finding", "never"):
            raise ValueError(f"stop_on must be 'failure', 'finding' or 'never', not {stop_on!r}")
        if task_return not in ("abort", "delete"):
            raise ValueError(f"task_return must be 'abort' or 'delete', not {task_return!r}")
        #: FreeRTOSConfig values (ESP-IDF defaults; see FREERTOS_CONFIG)
        self.config = _freertos_config(freertos_config)
        self.seed = seed
        self.strategy = strategy
        self._strategy = None if strategy is None or type(strategy) is Strategy else strategy
        self.stop_on = stop_on
        self.task_return = task_return
        self.livelock_limit = livelock_limit
        self.boot_time_ns = int(boot_time_ms * 1e6)
        self._mon: tuple = tuple(monitors)
        self._rec = _inline_recorder(self._mon)
        self._h = HookTable(self._mon, self._rec)
        self._sp_plain = not self._h.sched_point and self._strategy is None
        self.now_ns = 0
        self.findings: list[Finding] = []
        self.log: list[str] = []
        self.log_times: list[int] = []
        self.hw: dict[str, Any] = {}
        self.locals: dict[str, Any] = {}
        self.boot_count = 0
        self.n_choices = 0
        self.n_sched_points = 0
        self.choice_log: list[tuple[int, str, int]] = []
        self.failed: Finding | None = None
        self.serial_in: deque[int] = deque()
        self.boot_ns = 0
        self._booted = False
        self._until: int | None = None
        self._stop = False
        self.ended = False
        self._n_wakers = 0
        self._heap: list[list] = []
        self._seq = 0
        self._hash = 0
        self._rngs: dict[str, random.Random] = {}
        from emu.gpio import PinTable
        self.pins = PinTable(self)
        self._reset_machine()

    # ------------------------------------------------------------------ machine state

    def _reset_machine(self) -> None:
        self.cores = [Core(i) for i in range(NUM_CORES)]
        self.ready: list[deque[Task]] = [deque() for _ in range(configMAX_PRIORITIES)]
        self._mask = 0
        self.tasks: list[Task] = []
        self._next_tid = 0
        self._n_active = 0
        self._n_alive = 0
        self._main_started = False
        self._cur: Task | None = None
        self._isr_core: Core | None = None
        #: the running task, the ISR pseudo-task of the core in an interrupt, or None (kernel)
        self.actor: Task | None = None
        self._restart_pending = False
        self._dying = False
        self._same_instant = 0
        self._last_instant = -1
        self._sp_same = 0
        self._sp_instant = -1
        self.sys: dict[str, Any] = {}
        for c in self.cores:
            idle = self._new_task(f"IDLE{c.id}", None, None, 1024, 0, c.id, "freertos")
            self._remove_ready(idle)  # idle is the fallback of _select, never in a ready list
            idle.is_idle = True
            c.idle = idle
            c.current = idle
            idle.state = RUNNING
            idle.core = c.id
            isr = Task(-1 - c.id, f"ISR{c.id}", None, None, 0, configMAX_PRIORITIES, c.id, "")
            isr.is_isr = True
            isr.core = c.id
            c.isr_actor = isr
            c.idle_since = self.now_ns

    def attach(self, monitor: Any) -> None:
        """Attach a monitor (see :mod:`emu.hooks`) to this kernel."""
        self._mon = self._mon + (monitor,)
        self._rec = _inline_recorder(self._mon)
        self._h = HookTable(self._mon, self._rec)
        self._sp_plain = not self._h.sched_point and self._strategy is None
        if _current is self and hasattr(monitor, "on_start"):
            monitor.on_start(self)

    @property
    def monitors(self) -> tuple:
        return self._mon

    @property
    def current_task(self) -> Task | None:
        """The running task, or ``None`` in kernel or ISR context."""
        return None if self._isr_core is not None else self._cur

    @property
    def tick_count(self) -> int:
        """Core 0's tick count (1 kHz, from 0 at each boot, 32 bits as TickType_t)."""
        return ((self.now_ns - self.boot_ns) // NS_PER_TICK) & 0xFFFFFFFF

    def tick_now(self) -> int:
        """Ticks since this boot, unwrapped (for timeout arithmetic)."""
        return (self.now_ns - self.boot_ns) // NS_PER_TICK

    @property
    def uptime_ns(self) -> int:
        """Virtual time since this boot (what millis(), micros() and esp_timer count)."""
        return self.now_ns - self.boot_ns

    def rng(self, name: str) -> random.Random:
        """A deterministic random stream per (seed, name)."""
        r = self._rngs.get(name)
        if r is None:
            r = random.Random(f"{self.seed}:{name}")
            self._rngs[name] = r
        return r

    # ------------------------------------------------------------------ events

    def call_at(self, t_ns: int, fn: Callable, *args: Any, waker: bool = False) -> Handle:
        """Run ``fn(*args)`` in kernel context at ``t_ns``. ``waker``: it may wake tasks."""
        if t_ns < self.now_ns:
            t_ns = self.now_ns
        self._seq += 1
        ev = [int(t_ns), self._seq, fn, args, False]
        heapq.heappush(self._heap, ev)
        if waker:
            self._n_wakers += 1
            ev[2] = self._waker_call
            ev[3] = (fn, args)
        return Handle(ev, self, waker)

    def _waker_call(self, fn: Callable, args: tuple) -> None:
        self._n_wakers -= 1
        fn(*args)

    def _at(self, t_ns: int, fn: Callable, *args: Any) -> list:
        seq = self._seq = self._seq + 1
        ev = [t_ns, seq, fn, args, True]
        _heappush(self._heap, ev)
        return ev

    # ------------------------------------------------------------------ choice points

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

    # ------------------------------------------------------------------ tasks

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

    # ------------------------------------------------------------------ scheduling core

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

    # ------------------------------------------------------------------ blocking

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

    # ------------------------------------------------------------------ costs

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

    # ------------------------------------------------------------------ critical sections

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

    # ------------------------------------------------------------------ interrupts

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

    # ------------------------------------------------------------------ reports

    def context(self) -> str:
        """Where we are: task, core, virtual time (for error messages)."""
        a = self.actor
        where = "kernel" if a is None else f"task '{a.name}' core {a.core}"
        return f"[{where}, t={self.now_ns / 1e6:.6f} ms]"

    def _misuse(self, msg: str) -> None:
        raise FreeRTOSError(f"{msg} {self.context()}")

    def report(self, kind: str, message: str, *, severity: str = "error",
               stop: bool | None = None, **fields: Any) -> Finding:
        """Record a finding; stop the run if the stop policy says so."""
        a = self.actor
        f = Finding(kind=kind, message=message, time_ns=self.now_ns,
                    task=fields.pop("task", a.name if a is not None else None),
                    core=fields.pop("core", a.core if a is not None else None),
                    tasks=tuple(fields.pop("tasks", ())), sites=tuple(fields.pop("sites", ())),
                    severity=severity, data=fields)
        self.findings.append(f)
        if self._mon:
            for hook in self._h.finding:
                hook(f)
        if stop is None:
            stop = self.stop_on == "finding" or (
                self.stop_on == "failure" and severity == "failure")
        if stop and self.failed is None:
            self.failed = f
            self._stop = True
        return f

    def _crash(self, task: Task, e: BaseException, kind: str | None = None,
               tb: bool = True) -> None:
        if kind is None:
            kind = "misuse" if isinstance(e, FreeRTOSError) else "crash"
        core = task.core if task.core is not None else task.last_core
        text = "".join(traceback.format_exception(type(e), e, e.__traceback__)) if tb else ""
        msg = (f"Guru Meditation Error: Core {core} panic'ed ({type(e).__name__}) in task "
               f"'{task.name}' at t={self.now_ns / 1e6:.6f} ms: {e}")
        self.report(kind, msg + ("\n" + text if text else ""), severity="failure",
                    task=task.name, core=core, traceback=text, exception=e)

    # ------------------------------------------------------------------ Serial log

    def serial_write_line(self, line: str) -> None:
        """A complete Serial line, recorded with its virtual timestamp."""
        self.log.append(line)
        self.log_times.append(self.now_ns)
        self._hash = hash((self._hash, zlib.crc32(line.encode())))
        if self._mon:
            if self._rec is not None:
                self._rec_event("serial", {"line": line})
            for hook in self._h.event:
                hook(self.now_ns, self.actor, "serial", {"line": line})

    def event(self, kind: str, fields: dict[str, Any] | None = None, /, **kw: Any) -> None:
        """A device, bus or user event for the monitors and the trace: its fields as keywords,
        or as a dict the monitors may keep (pass a fresh one)."""
        if self._rec is not None:
            if fields is None:
                fields = kw
            self._rec_event(kind, fields)
        hooks = self._h.event
        if hooks:
            a = self.actor
            if fields is None:
                fields = kw
            for hook in hooks:
                hook(self.now_ns, a, kind, fields)

    def _rec_event(self, kind: str, fields: Any) -> None:
        """Recorder.event, inline: the record, and its fields kept for the chunk."""
        rec = self._rec
        a = self.actor
        k = rec._sget(kind)
        if k is None:
            k = rec._str(kind)
        rec._fields.append(fields)
        w = rec._buf
        w += (_W_EVENT, self.now_ns, _W_NO_TASK if a is None else a.id, k)
        if len(w) >= rec._limit:
            rec._flush()

    def _api_event(self, op: str, obj: Any, ok: bool, value: Any = None,
                   sync: bool | None = None) -> None:
        """Report the actor's RTOS API event ``op`` on ``obj`` to the monitors; ``sync`` True:
        it released ``obj`` (the edge is reported first), False: it acquired it (after)."""
        h = self._h
        a = self.actor
        t = self.now_ns
        if sync is True:
            for hook in h.sync:
                hook(t, a, obj, True)
        rec = self._rec
        if rec is not None:  # Recorder.api, inline
            p = rec._sget(op)
            if p is None:
                p = rec._str(op)
            o = rec._oget(obj)  # kernel objects hash by identity
            if o is None:
                o = rec._obj(obj)
            v = value
            if v.__class__ is not int:  # counts, depths and masks; None for "no value"
                v = int(v) if isinstance(v, int) else _W_NONE
            w = rec._buf
            w += (_W_API if ok else _W_API_FAIL, t, _W_NO_TASK if a is None else a.id, p, o, v)
            if len(w) >= rec._limit:
                rec._flush()
        for hook in h.api:
            hook(t, a, op, obj, ok, value)
        if sync is False:
            for hook in h.sync:
                hook(t, a, obj, False)

    @property
    def wants_events(self) -> bool:
        """Whether a monitor takes :meth:`event` (so callers can skip building one)."""
        return bool(self._h.event) or self._rec is not None

    def i2c_event(self, bus: str, addr: int, rw: str, nbytes: int, start_ns: int, dur_ns: int,
                  result: str) -> None:
        """An I2C transaction segment for the monitors and the trace (an "i2c" event)."""
        rec = self._rec
        if rec is not None:  # Recorder.i2c, inline
            sget = rec._sget
            b, r, res = sget(bus), sget(rw), sget(result)
            if b is None or r is None or res is None:
                b, r, res = rec._str(bus), rec._str(rw), rec._str(result)
            a = self.actor
            w = rec._buf
            w += (_W_I2C, self.now_ns, _W_NO_TASK if a is None else a.id, b, addr, r, nbytes,
                  start_ns, dur_ns, res)
            if len(w) >= rec._limit:
                rec._flush()
        hooks = self._h.i2c
        if hooks:
            a = self.actor
            for hook in hooks:
                hook(self.now_ns, a, bus, addr, rw, nbytes, start_ns, dur_ns, result)

    def signal_event(self, name: str, value: Any) -> None:
        """A device signal changed (a "signal" event: VCD variable, Perfetto counter)."""
        rec = self._rec
        if rec is not None:  # Recorder.signal, inline: the value kept for the chunk
            n = rec._sget(name)
            if n is None:
                n = rec._str(name)
            rec._fields.append(value)
            a = self.actor
            w = rec._buf
            w += (_W_SIGNAL, self.now_ns, _W_NO_TASK if a is None else a.id, n)
            if len(w) >= rec._limit:
                rec._flush()
        hooks = self._h.signal
        if hooks:
            a = self.actor
            for hook in hooks:
                hook(self.now_ns, a, name, value)

    def range_event(self, name: str, begin: bool) -> None:
        """A user range without arguments opened or closed (a "range" event)."""
        rec = self._rec
        if rec is not None:  # Recorder.range, inline
            n = rec._sget(name)
            if n is None:
                n = rec._str(name)
            a = self.actor
            w = rec._buf
            w += (_W_RANGE, self.now_ns, _W_NO_TASK if a is None else a.id, n, 1 if begin else 0)
            if len(w) >= rec._limit:
                rec._flush()
        hooks = self._h.range
        if hooks:
            a = self.actor
            for hook in hooks:
                hook(self.now_ns, a, name, begin)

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

    def locks_held(self, actor: Any) -> tuple:
        """The mutexes ``actor`` holds and the muxes its core holds (for lockset analysis)."""
        if actor is None:
            return ()
        held = tuple(actor.held) if not actor.is_isr else ()
        core = self.cores[actor.core] if actor.core is not None else None
        if core is not None and core.crit_muxes:
            return held + tuple(core.crit_muxes)
        return held

    @property
    def has_pending_events(self) -> bool:
        """Whether any scheduled event is still to run."""
        return any(ev[2] is not None for ev in self._heap)

    def event_hash(self) -> str:
        """A hash over the run's switches, Serial lines and non-nominal answers (determinism)."""
        return f"{self._hash & 0xFFFFFFFFFFFFFFFF:016x}-{self.n_choices:x}"

    # ------------------------------------------------------------------ restart

    def restart(self) -> None:
        """esp_restart: every task ends and the app starts again; devices keep their state."""
        self._restart_pending = True
        if self._cur is not None and self._isr_core is None:
            raise _Restart()

    def _do_restart(self) -> None:
        self._kill_all()
        kept = [ev for ev in self._heap if not ev[4] and ev[2] is not None]
        self._heap[:] = kept
        heapq.heapify(self._heap)
        self.boot_count += 1
        self.locals = {}
        self.sys = {}
        self.serial_write_line("ets Jun  8 2016 00:22:57")
        self.serial_write_line("rst:0xc (RTC_SW_CPU_RST),boot:0x8 (SPI_FAST_FLASH_BOOT)")
        self._reset_machine()
        self.boot_ns = self.now_ns  # the new boot's time zero: ticks, millis and esp_timer
        self._boot(self.now_ns + self.boot_time_ns)

    def _kill_all(self) -> None:
        self._dying = True
        for t in list(self.tasks):
            g = t.glet
            if not t.is_idle:
                t.state = DELETED
            if g is not None and not g.dead and g is not greenlet.getcurrent():
                self._cur = self.actor = t
                try:
                    g.throw(TaskKilled())
                except TaskKilled:
                    pass
        self._cur = self.actor = None
        self._dying = False
        # drop pending task events: they reference dead tasks and check their state anyway

    # ------------------------------------------------------------------ run

    def _boot(self, at_ns: int) -> None:
        if self._strategy is not None:
            self._strategy.begin(self)  # before the first choice: core 1's tick phase
        self.tick_phase_ns = self.choose("tick_phase", 1000) * 1000
        self._at(at_ns, self._start_main)
        for hook in self._h.on_start:
            hook(self)

    def _start_main(self) -> None:
        self._main_started = True
        t = self.create_task(self._app_main_wrapper, "main", 3584, None, 1, 0, site="esp-idf")
        t.extra["main"] = True
        from emu.timers import TimerService  # vTaskStartScheduler: xTimerCreateTimerTask
        TimerService.get(self)

    def _app_main_wrapper(self, _arg: Any) -> None:
        self._app_main()

    def run(self, app_main: Callable[[], Any] | None = None,
            until_ms: float | None = None) -> Kernel:
        """Run ``app_main`` as ESP-IDF's main task until ``until_ms``, no task left, or failure.

        A run stopped at ``until_ms`` can be continued with ``k.run(until_ms=later)``; the
        tasks are ended by :meth:`close` (or when the run ends for good).
        """
        global _current
        if _current is not None and _current is not self:
            raise RuntimeError("another Kernel is running in this thread")
        if app_main is not None:
            if self._booted:
                raise RuntimeError("this Kernel already ran a program; continue it with "
                                   "k.run(until_ms=...) or make a new Kernel")
            self._app_main = app_main
        elif not self._booted:
            raise RuntimeError("k.run() needs an app_main the first time")
        self._sched = greenlet.getcurrent()
        for t in self.tasks:
            if t.glet is not None and not t.glet.dead:
                t.glet.parent = self._sched
        until_ns = None if until_ms is None else int(round(until_ms * 1_000_000))
        self._until = until_ns
        prev = _current
        _current = self
        try:
            if not self._booted:
                self._booted = True
                self._boot(self.now_ns)
            self.ended = self._loop(until_ns)
        finally:
            if self.ended or self._stop:
                self._kill_all()
            _current = prev
            for hook in self._h.on_end:
                hook(self)
        return self

    def close(self) -> None:
        """End every task of a paused run (their ``finally`` blocks run now, deterministically)."""
        global _current
        prev = _current
        _current = self
        try:
            self._kill_all()
        finally:
            _current = prev

    def _loop(self, until_ns: int | None) -> bool:
        """The event loop; returns True when the run is over (not merely paused at until)."""
        heap = self._heap
        c0, c1 = self.cores
        pop = heapq.heappop
        while not self._stop:
            if c0.runnable or c1.runnable:
                t = self._pick_runnable()
                if t is None:
                    return True
                self._cur = self.actor = t
                t.glet.switch(t)
                self._cur = self.actor = None
                if self._restart_pending:
                    self._restart_pending = False
                    self._do_restart()
                    c0, c1 = self.cores
                continue
            if self._main_started:
                if self._n_alive <= 0:
                    return True  # no task left
                if self._n_active <= 0 and self._n_wakers <= 0:
                    self._report_deadlock()
                    return True
            if not heap:
                return True
            ev = heap[0]
            if until_ns is not None and ev[0] > until_ns:
                self.now_ns = max(self.now_ns, until_ns)
                return False
            pop(heap)
            fn = ev[2]
            if fn is None:
                continue
            self.now_ns = ev[0]
            fn(*ev[3])
            if self._restart_pending:
                self._restart_pending = False
                self._do_restart()
                c0, c1 = self.cores
        return True

    def _report_deadlock(self) -> None:
        waits = []
        for t in self.tasks:
            if t.is_idle or t.state == DELETED or t.extra.get("system"):
                continue
            if t.state == SUSPENDED:
                waits.append(f"'{t.name}' is suspended")
            else:
                obj = t.wait_obj
                what = "?" if obj is None else (
                    obj.describe() if hasattr(obj, "describe") else repr(obj))
                waits.append(f"'{t.name}' waits forever ({t.wait_reason}) on {what}")
        self.report("deadlock", "every task is blocked for ever: " + "; ".join(waits),
                    severity="failure", task=None, core=None,
                    tasks=[t.name for t in self.tasks if not t.is_idle and t.state != DELETED
                           and not t.extra.get("system")])


_TIMEOUT_FN = Kernel._timeout
