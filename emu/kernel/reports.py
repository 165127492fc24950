"""What the kernel tells its user and its detectors: findings (and the stop policy they
trigger), crash and deadlock reports, the context of an error message, the locks an actor
holds (for lockset analysis), and the run's event hash (the determinism check)."""

from __future__ import annotations

import traceback
from typing import Any

from emu.errors import Finding, FreeRTOSError
from emu.kernel.tcb import DELETED, SUSPENDED, Task


class Reports:
    """Kernel mixin: findings, crash and deadlock reports, locksets, the event hash."""

    __slots__ = ()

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

    def locks_held(self, actor: Any) -> tuple:
        """The mutexes ``actor`` holds and the muxes its core holds (for lockset analysis)."""
        if actor is None:
            return ()
        held = tuple(actor.held) if not actor.is_isr else ()
        core = self.cores[actor.core] if actor.core is not None else None
        if core is not None and core.crit_muxes:
            return held + tuple(core.crit_muxes)
        return held

    def event_hash(self) -> str:
        """A hash over the run's switches, Serial lines and non-nominal answers (determinism)."""
        return f"{self._hash & 0xFFFFFFFFFFFFFFFF:016x}-{self.n_choices:x}"
