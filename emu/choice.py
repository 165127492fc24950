"""Choice points and the strategy interface that answers them.

Every nondeterministic decision of a run goes through ``Kernel.choose(kind, n)``; a strategy
answers with an integer in ``[0, n)``; 0 is the nominal answer. The kernel logs each non-zero
answer as ``(index, kind, answer)``, so a run replays exactly from its log.
"""

from __future__ import annotations

from typing import Any

#: The kinds of choice point, with what their answer means.
CHOICE_KINDS: dict[str, str] = {
    "order": "which of the cores runnable at the same instant runs first (index into core ids)",
    "spin": "1: the releaser may take a released spinlock back once before its spinner gets it",
    "jitter": "extra cost in µs on a cpu_us(..., jitter_us=J) segment, 0..J",
    "tick_phase": "offset in µs of core 1's tick against core 0's, 0..999",
    "delay": "µs the running task is held at a scheduling point before it continues",
    "device": "a device latency draw (units defined by the device)",
}


class Strategy:
    """Answers choice points. Subclasses override :meth:`choose`; the base answers 0 (nominal)."""

    #: Largest delay (µs) offered at a scheduling point ("delay" choices get n = this + 1).
    max_delay_us: int = 0

    def begin(self, kernel: Any) -> None:
        """Called when a run (or a reboot within it) starts."""

    def choose(self, kind: str, n: int, task: Any, index: int) -> int:
        """Answer choice number ``index`` of ``kind`` with 0 <= answer < n."""
        return 0


class Nominal(Strategy):
    """The nominal schedule: every answer 0 (the kernel also takes this fast path for ``None``)."""
