"""A test monitor: g_i2cMutex hold intervals and failed takes per task."""

from __future__ import annotations

from typing import Any

from emu.hooks import Monitor


class MutexHolds(Monitor):
    """Per-task hold intervals of g_i2cMutex and failed takes."""

    def __init__(self) -> None:
        self.since: dict[str, int] = {}
        self.holds: list[tuple[str, int, int]] = []
        self.failed: list[tuple[str, int]] = []

    def api(self, t_ns: int, actor: Any, op: str, obj: Any, ok: bool, value: Any) -> None:
        if getattr(obj, "name", None) != "g_i2cMutex" or actor is None:
            return
        if op == "take" and ok:
            self.since[actor.name] = t_ns
        elif op == "take":
            self.failed.append((actor.name, t_ns))
        elif op == "give" and actor.name in self.since:
            self.holds.append((actor.name, self.since.pop(actor.name), t_ns))

    def hold_ms(self, task: str, after_ns: int = 0) -> list[float]:
        """``task``'s holds (ms) that began at or after ``after_ns``."""
        return [(b - a) / 1e6 for n, a, b in self.holds if n == task and a >= after_ns]

    def longest(self, task: str, after_ns: int = 0) -> float:
        """``task``'s longest hold (ms) that began at or after ``after_ns``."""
        return max(self.hold_ms(task, after_ns), default=0.0)

    def failures(self, task: str, after_ns: int = 0, before_ns: int = 1 << 62) -> int:
        """Failed takes by ``task`` in [after_ns, before_ns)."""
        return sum(1 for n, t in self.failed if n == task and after_ns <= t < before_ns)
