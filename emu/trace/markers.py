"""User markers for port code: instants, named ranges and counters in the trace.

They go through ``current_kernel().event(kind, ...)`` so any monitor sees them; with no monitor
taking events they cost a check, and outside a run they do nothing. Ranges belong to
the task that opens them and must nest (use the context manager)::

    from emu.trace import markers
    with markers.span("control step"):
        ...
    markers.instant("frame ready", seq=n)
    markers.counter("queue backlog", len(backlog))
    markers.signal("motor_pwm_fl", duty)     # a device signal (VCD, Perfetto counter)
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from emu.kernel import Kernel, running_kernel

#: event kind -> fields, as the recorder stores them and the exporters read them
KINDS: dict[str, tuple[str, ...]] = {
    "marker": ("name", "...args"),
    "range": ("name", "phase: begin|end", "...args"),
    "counter": ("name", "value"),
    "signal": ("name", "value"),
}


def _listener() -> Kernel | None:
    """The running kernel if a monitor takes events, else None."""
    k = running_kernel()
    return k if k is not None and k.wants_events else None


def instant(name: str, **args: Any) -> None:
    """A point event on the calling task's marker track."""
    k = _listener()
    if k is not None:
        k.event("marker", {"name": name, **args})


def begin(name: str, **args: Any) -> None:
    """Open a named range on the calling task (close it with :func:`end`)."""
    if not args:
        k = running_kernel()
        if k is not None:
            k.range_event(name, True)
        return
    k = _listener()
    if k is not None:
        k.event("range", {"name": name, "phase": "begin", **args})


def end(name: str) -> None:
    """Close the calling task's innermost open range called ``name``."""
    k = running_kernel()
    if k is not None:
        k.range_event(name, False)


@contextmanager
def span(name: str, **args: Any) -> Iterator[None]:
    """A named range around a block of code."""
    begin(name, **args)
    try:
        yield
    finally:
        end(name)


def counter(name: str, value: float) -> None:
    """A user counter track takes ``value``."""
    k = _listener()
    if k is not None:
        k.event("counter", {"name": name, "value": value})


def signal(name: str, value: float) -> None:
    """A device signal (pin level, PWM duty) changes to ``value``."""
    k = running_kernel()
    if k is not None:
        k.signal_event(name, value)
