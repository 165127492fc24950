"""Errors and findings: what the kernel reports instead of tracebacks into itself."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


class FreeRTOSError(Exception):
    """API misuse (a blocking call in a critical section, a deleted object, ...), with context."""


class TaskKilled(BaseException):
    """Thrown into a task's greenlet when its run ends, it is deleted, or the chip restarts."""


class StopRun(BaseException):
    """Raised inside the kernel to end a run early (a failure with stop-on-failure)."""


@dataclass
class Finding:
    """One thing a run found: a crash, a misuse, a race, a deadlock, a deadline overrun, ...

    ``kind`` is a short machine name, ``message`` the human report. ``sites`` holds the call
    sites involved ("file:line"), ``tasks`` the task names; ``data`` anything else a detector adds.
    """

    kind: str
    message: str
    time_ns: int = 0
    task: str | None = None
    core: int | None = None
    tasks: tuple[str, ...] = ()
    sites: tuple[str, ...] = ()
    severity: str = "error"
    data: dict[str, Any] = field(default_factory=dict)

    def __str__(self) -> str:
        return f"[{self.kind}] t={self.time_ns / 1e6:.6f} ms: {self.message}"

    def to_json(self) -> dict[str, Any]:
        """The finding as a replay file stores it (``data`` is not kept)."""
        return {"kind": self.kind, "message": self.message, "time_ns": self.time_ns,
                "task": self.task, "core": self.core, "tasks": list(self.tasks),
                "sites": list(self.sites), "severity": self.severity}

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> Finding:
        """A finding read back from :meth:`to_json`'s form (missing fields: the defaults)."""
        return cls(d["kind"], d.get("message", ""), time_ns=d.get("time_ns", 0),
                   task=d.get("task"), core=d.get("core"), tasks=tuple(d.get("tasks", ())),
                   sites=tuple(d.get("sites", ())), severity=d.get("severity", "error"))
