"""The observer interface: what the kernel tells recorders and detectors, and when.

A monitor subclasses :class:`Monitor` and overrides what it needs; ``Kernel(monitors=[m])`` or
``k.attach(m)`` attaches it. With no monitor attached the kernel skips every call, so
observation is free when off. ``actor`` is the running :class:`~emu.kernel.Task`, a core's ISR
pseudo-task (``actor.is_isr``), or ``None`` for kernel context (tick, timeouts).
"""

from __future__ import annotations

from types import MethodType
from typing import Any


class Monitor:
    """Base class with a no-op for every kernel event."""

    def on_start(self, kernel: Any) -> None:
        """The run begins (and again after each ``esp_restart``; see ``kernel.boot_count``)."""

    def on_end(self, kernel: Any) -> None:
        """The run ended (until reached, no task left, or a failure)."""

    def task_create(self, t_ns: int, task: Any, parent: Any) -> None:
        """``parent`` created ``task`` (a happens-before edge parent -> task)."""

    def task_delete(self, t_ns: int, task: Any) -> None:
        """``task`` was deleted or returned."""

    def switch(self, t_ns: int, core: int, prev: Any, nxt: Any) -> None:
        """The task running on ``core`` changed from ``prev`` to ``nxt`` (either may be idle)."""

    def task_state(self, t_ns: int, task: Any, state: str, reason: str | None, obj: Any) -> None:
        """``task`` became "ready", "blocked" (with reason and object), "suspended" or "deleted"."""

    def blocked(self, t_ns: int, task: Any, reason: str, obj: Any, core: int, nxt: Any) -> None:
        """``task`` blocked (``reason``, ``obj``) and ``core`` switched to ``nxt``: the
        "blocked" state and the switch, in one call at the switch (a monitor that does not
        take it gets the two at their own points, the state before the switch happens)."""
        self.task_state(t_ns, task, "blocked", reason, obj)
        self.switch(t_ns, core, task, nxt)

    def io_wait(self, t_ns: int, wake_ns: int, core: int, task: Any, idle: Any, reason: str,
                obj: Any) -> None:
        """``task`` waited for I/O from ``t_ns`` to ``wake_ns`` while ``core`` idled, nothing
        else happening meanwhile (the kernel's I/O fast path). The default reports it as the
        four events it stands for; a recorder may store it as one."""
        self.task_state(t_ns, task, "blocked", reason, obj)
        self.switch(t_ns, core, task, idle)
        self.task_state(wake_ns, task, "ready", None, None)
        self.switch(wake_ns, core, idle, task)

    def api(self, t_ns: int, actor: Any, op: str, obj: Any, ok: bool, value: Any) -> None:
        """An RTOS API event: op in take/give/timeout/send/receive/peek/overwrite/notify/
        notify_take/notify_wait/evt_set/evt_clear/evt_wait/timer_fire/...; ``value`` is a depth,
        count or bit mask where one applies."""

    def wake(self, t_ns: int, waker: Any, obj: Any, task: Any) -> None:
        """An operation of ``waker`` on ``obj`` unblocked ``task`` (a give -> take flow)."""

    def woken(self, t_ns: int, waker: Any, obj: Any, task: Any) -> None:
        """``wake`` and then ``task``'s "ready" state, in one call (the kernel's wake path)."""
        self.wake(t_ns, waker, obj, task)
        self.task_state(t_ns, task, "ready", None, None)

    def sync(self, t_ns: int, actor: Any, obj: Any, release: bool) -> None:
        """A happens-before edge end: ``release`` (give, send, notify, set, mux exit) or acquire."""

    def crit(self, t_ns: int, core: int, mux: Any, enter: bool, spin_ns: int) -> None:
        """A critical section on ``core`` entered (after ``spin_ns`` spinning) or exited."""

    def isr(self, t_ns: int, core: int, name: str, enter: bool) -> None:
        """An interrupt handler entered or left on ``core``."""

    def access(self, t_ns: int, actor: Any, cell: Any, write: bool, site: str) -> None:
        """An instrumented shared-state load or store (emu.shared)."""

    def sched_point(self, t_ns: int, actor: Any, index: int) -> None:
        """A scheduling point (each API call, each shared access) with its running index."""

    def event(self, t_ns: int, actor: Any, kind: str, fields: dict[str, Any]) -> None:
        """A device, bus or user event (``kind`` "i2c", "marker", "range", "counter", ...)."""

    def i2c(self, t_ns: int, actor: Any, bus: str, addr: int, rw: str, nbytes: int,
            start_ns: int, dur_ns: int, result: str) -> None:
        """An I2C transaction segment (``rw`` "w" or "r"; ``result`` "ok", "nack_addr", ...).
        The default reports it as the ``event`` of kind "i2c" with these fields."""
        self.event(t_ns, actor, "i2c", {"bus": bus, "addr": addr, "rw": rw, "nbytes": nbytes,
                                        "start_ns": start_ns, "dur_ns": dur_ns,
                                        "result": result})

    def signal(self, t_ns: int, actor: Any, name: str, value: Any) -> None:
        """A device signal (pin level, PWM duty) changed to ``value``. The default reports it
        as the ``event`` of kind "signal" with fields name and value."""
        self.event(t_ns, actor, "signal", {"name": name, "value": value})

    def range(self, t_ns: int, actor: Any, name: str, begin: bool) -> None:
        """A user range without arguments opened (``begin``) or closed on the actor's track.
        The default reports it as the ``event`` of kind "range" with fields name and phase."""
        self.event(t_ns, actor, "range", {"name": name, "phase": "begin" if begin else "end"})

    def finding(self, finding: Any) -> None:
        """A finding was reported."""


HOOKS: tuple[str, ...] = tuple(
    n for n, v in vars(Monitor).items() if callable(v) and not n.startswith("_"))

#: hooks whose default implementation calls others: taken from a monitor that overrides any
COMPOSITE: dict[str, tuple[str, ...]] = {
    "io_wait": ("task_state", "switch"), "i2c": ("event",), "signal": ("event",),
    "range": ("event",), "woken": ("wake", "task_state")}

#: hooks standing for two calls the kernel makes at two points: only the monitors that take
#: the hook get it; the others get its parts at their own points (``HookTable.<hook>_<part>``)
SPLIT: dict[str, tuple[str, ...]] = {"blocked": ("task_state", "switch")}

#: hooks the kernel records itself into an inline recorder's words (see ``Kernel._rec``): that
#: monitor is left out of these hooks, as the kernel writes what its methods would have written
INLINE: frozenset[str] = frozenset(
    ("switch", "blocked", "task_state", "io_wait", "woken", "api", "crit", "isr", "event", "i2c",
     "signal", "range"))


def _handles(m: Any, name: str) -> bool:
    fn = getattr(m, name, None)
    return fn is not None and getattr(fn, "__func__", None) is not getattr(Monitor, name) \
        and not getattr(fn, "noop_hook", False)


class HookTable:
    """Per hook, the callables of the monitors that implement it.

    Monitor's own no-ops, and any callable marked ``noop_hook = True``, are left out, so an
    event nobody handles costs one empty loop. A :data:`COMPOSITE` hook is taken from every
    monitor that handles it or any of the hooks its default calls; a :data:`SPLIT` hook only
    from the monitors that handle it, with ``<hook>_<part>`` lists for the others. ``inline``:
    a monitor the kernel records for itself, left out of the :data:`INLINE` hooks.
    """

    def __init__(self, monitors: tuple[Any, ...], inline: Any = None) -> None:
        for name in HOOKS:
            parts = (name, *COMPOSITE.get(name, ()))
            skip = inline if name in INLINE else None
            fns = tuple(getattr(m, name, None) or MethodType(getattr(Monitor, name), m)
                        for m in monitors
                        if m is not skip and any(_handles(m, n) for n in parts))
            setattr(self, name, fns)
        for name, parts in SPLIT.items():
            rest = [m for m in monitors if not _handles(m, name)]
            for part in parts:
                setattr(self, f"{name}_{part}",
                        tuple(getattr(m, part) for m in rest if _handles(m, part)))
