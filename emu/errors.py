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
