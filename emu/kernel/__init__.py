"""The virtual machine: integer-nanosecond time, an event queue, two cores, tasks as greenlets.

Scheduling follows ESP-IDF's SMP FreeRTOS: each core runs the highest-priority ready task its
affinity allows; a task made ready preempts at once (the waking core first, then the other);
equal priorities round-robin at each tick; a 1 kHz tick, core 0 owning the tick count; delays
wake on tick boundaries. Python code runs in zero virtual time; time passes only in events,
cost segments (``cpu_ns``), busy-waits, and I/O waits (``block_ns``). Every nondeterministic
decision is a choice point answered by the strategy (see :mod:`emu.choice`).

This module composes :class:`Kernel` from one mixin per concern (its docstring maps them) and
holds what must stay at ``emu.kernel`` itself: the running kernel (``_current``, which hot
paths elsewhere read as ``emu.kernel._current``, so :meth:`Kernel.run` and :meth:`Kernel.close`
that set it live here), the constructor and machine reset, and the names other modules import
from ``emu.kernel``.
"""

from __future__ import annotations

import random
from collections import deque
from collections.abc import Callable, Iterable
from typing import Any

from greenlet import greenlet

from emu.choice import Strategy
from emu.errors import Finding
from emu.hooks import HookTable
from emu.kernel.blocking import _TIMEOUT_FN as _TIMEOUT_FN
from emu.kernel.blocking import ABORTED, Blocking
from emu.kernel.blocking import _Aborted as _Aborted
from emu.kernel.choice_points import ChoicePoints
from emu.kernel.config import (
    FREERTOS_CONFIG,
    NS_PER_TICK,
    NUM_CORES,
    SPIN_REWIN_LIMIT,
    configMAX_PRIORITIES,
    configTICK_RATE_HZ,
    portMAX_DELAY,
    tskNO_AFFINITY,
)
from emu.kernel.config import _freertos_config as _freertos_config
from emu.kernel.costs import Costs
from emu.kernel.critical import CriticalSections
from emu.kernel.event_loop import EventLoop, Handle
from emu.kernel.isr import Interrupts
from emu.kernel.recording import Recording
from emu.kernel.recording import _inline_recorder as _inline_recorder
from emu.kernel.reports import Reports
from emu.kernel.restart import Restart
from emu.kernel.restart import _Restart as _Restart
from emu.kernel.sched import _SWITCHED as _SWITCHED
from emu.kernel.sched import Scheduler
from emu.kernel.sites import _short as _short
from emu.kernel.sites import caller_site, short_path
from emu.kernel.task_lifecycle import TaskLifecycle
from emu.kernel.tcb import BLOCKED, DELETED, READY, RUNNING, SUSPENDED, Core, Task

__all__ = [
    "ABORTED", "BLOCKED", "DELETED", "FREERTOS_CONFIG", "NS_PER_TICK", "NUM_CORES", "READY",
    "RUNNING", "SPIN_REWIN_LIMIT", "SUSPENDED", "Core", "Handle", "Kernel", "Task",
    "caller_site", "configMAX_PRIORITIES", "configTICK_RATE_HZ", "current_kernel",
    "portMAX_DELAY", "running_kernel", "short_path", "tskNO_AFFINITY",
]

_current: Kernel | None = None


def current_kernel() -> Kernel:
    """The kernel of the running task (or the one whose run is in progress)."""
    if _current is None:
        raise RuntimeError("no emulated kernel is running (call this from a task in Kernel.run)")
    return _current


def running_kernel() -> Kernel | None:
    """The kernel whose run is in progress, or None (cheap; for instrumentation fast paths)."""
    return _current


class Kernel(EventLoop, Scheduler, TaskLifecycle, Blocking, Costs, CriticalSections, Interrupts,
             ChoicePoints, Recording, Reports, Restart):
    """A deterministic dual-core ESP-IDF FreeRTOS machine in virtual time.

    ``Kernel(seed=0, strategy=None)``; ``k.run(app_main, until_ms=None)`` starts ``app_main`` as
    the first task (ESP-IDF's main task: core 0, priority 1) and returns when virtual time reaches
    ``until_ms``, when no task is left, or at a failure. ``stop_on``: "failure" (crash, misuse,
    deadlock; the default), "finding" (any finding), or "never". ``freertos_config`` overrides
    FreeRTOSConfig values (:data:`FREERTOS_CONFIG`: ESP-IDF's defaults), kept in ``k.config``.

    Where each concern lives (one class, composed of slot-less mixins; no call goes through an
    extra layer): construction, machine reset, monitors (``attach``) and ``run``/``close`` here;
    virtual time, the event heap, boot and the event loop in :mod:`emu.kernel.event_loop`;
    ready lists, core selection, dispatch, preemption, round-robin ticks and greenlet switches
    in :mod:`emu.kernel.sched`; create/delete/suspend/resume/priorities in
    :mod:`emu.kernel.task_lifecycle`; block, I/O waits, timeouts and wake in
    :mod:`emu.kernel.blocking`; CPU cost segments in :mod:`emu.kernel.costs`; portMUX critical
    sections, spinning and scheduler suspension in :mod:`emu.kernel.critical`; ISRs in
    :mod:`emu.kernel.isr`; choice and scheduling points (holds, the livelock guard) in
    :mod:`emu.kernel.choice_points`; the inline recording seam (events, API calls, I2C,
    signals, ranges, Serial) in :mod:`emu.kernel.recording`; findings, crash and deadlock
    reports, locksets and the event hash in :mod:`emu.kernel.reports`; esp_restart in
    :mod:`emu.kernel.restart`; the Task and Core records in :mod:`emu.kernel.tcb`, constants
    and FreeRTOSConfig in :mod:`emu.kernel.config`, source sites in :mod:`emu.kernel.sites`.
    """

    # Slots keep attribute and method access on CPython's fast paths (an instance with more
    # than about 30 attributes in its __dict__ loses them: method calls cost ~60 % more).
    # The __dict__ slot still takes any other attribute. (The mixins have empty slots.)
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

    def rng(self, name: str) -> random.Random:
        """A deterministic random stream per (seed, name)."""
        r = self._rngs.get(name)
        if r is None:
            r = random.Random(f"{self.seed}:{name}")
            self._rngs[name] = r
        return r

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
