"""The kernel's records: :class:`Task` (a TCB and its greenlet), :class:`Core` (what a core
runs, its critical/ISR/scheduler-suspend state and pending lists), and the task states.

Data only; the behaviour that moves tasks between states lives in the scheduler, lifecycle and
blocking modules of :mod:`emu.kernel`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from greenlet import greenlet

READY, RUNNING, BLOCKED, SUSPENDED, DELETED = "ready", "running", "blocked", "suspended", "deleted"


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
