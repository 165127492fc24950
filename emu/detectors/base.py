"""The detector base class, the set that multiplexes detectors onto one monitor, finding filters."""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from fnmatch import fnmatchcase
from typing import Any

import emu
from emu.errors import Finding
from emu.hooks import Monitor
from emu.kernel import short_path

#: Severities in increasing order; "failure" findings (crash, misuse, deadlock) stop a run.
SEVERITIES = ("warning", "error", "failure")
SEVERITY_RANK = {s: i for i, s in enumerate(SEVERITIES)}

#: Monitor events a detector may override (dispatched only to the detectors that do).
EVENTS = ("task_create", "task_delete", "switch", "task_state", "api", "wake", "sync", "crit",
          "isr", "access", "sched_point", "event", "finding")

_EMU_DIR = os.path.dirname(os.path.abspath(emu.__file__)) + os.sep
_GREENLET = "greenlet"


_PORT_FILES: dict[Any, str | None] = {}  # code object -> short file name, None inside emu


def port_site(skip: int = 1) -> str:
    """``file:line`` of the innermost frame outside the ``emu`` package (the port's call site)."""
    f = sys._getframe(skip)
    files = _PORT_FILES
    while f is not None:
        code = f.f_code
        try:
            name = files[code]
        except KeyError:
            fn = code.co_filename
            name = files[code] = None if fn.startswith(_EMU_DIR) or _GREENLET in fn \
                else short_path(fn)
        if name is not None:
            return f"{name}:{f.f_lineno}"
        f = f.f_back
    return "?"


def rank(severity: str) -> int:
    """The order of ``severity`` in :data:`SEVERITIES` (unknown severities rank as errors)."""
    return SEVERITY_RANK.get(severity, 1)


@dataclass(frozen=True)
class Accept:
    """A known finding to accept: kind and site are glob patterns, message a substring.

    ``Accept("race", site="services/motion_service.py:*")`` accepts every race with a site in
    that file. Empty fields match anything.
    """

    kind: str = "*"
    site: str = "*"
    message: str = ""

    def matches(self, kind: str, sites: Sequence[str], message: str) -> bool:
        if not fnmatchcase(kind, self.kind):
            return False
        if self.site != "*" and not any(fnmatchcase(s, self.site) for s in sites):
            return False
        return self.message in message

    @classmethod
    def parse(cls, text: str) -> Accept:
        """``KIND`` or ``KIND@SITE`` (the command line's ``--accept``)."""
        kind, _, site = text.partition("@")
        return cls(kind or "*", site or "*")

    def to_json(self) -> dict[str, str]:
        return {"kind": self.kind, "site": self.site, "message": self.message}


def accepted(f: Finding, rules: Iterable[Accept]) -> bool:
    """Whether any rule accepts finding ``f``."""
    return any(r.matches(f.kind, f.sites, f.message) for r in rules)


class Detector(Monitor):
    """A monitor that turns kernel events into findings through :meth:`emit`.

    Subclasses set ``name`` (the switch that turns it off), ``kinds`` (finding kinds it
    reports), override :meth:`reset` for per-run state and the :class:`~emu.hooks.Monitor`
    events they need. ``self.k`` is the kernel of the run.
    """

    name = "detector"
    kinds: tuple[str, ...] = ()

    def __init__(self) -> None:
        self.k: Any = None
        self._sink: DetectorSet | None = None

    def on_start(self, kernel: Any) -> None:
        self.k = kernel
        self.reset()

    def reset(self) -> None:
        """Clear the per-run state (called at the start of each run and after a reboot)."""

    def options(self) -> dict[str, Any]:
        """The constructor options (JSON values) that rebuild this detector for a replay."""
        return {}

    def emit(self, kind: str, message: str, *, severity: str = "error",
             tasks: Sequence[str] = (), sites: Sequence[str] = (), **data: Any) -> Finding | None:
        """Report a finding unless it is accepted; stop the run if the set's policy says so."""
        sink = self._sink
        if sink is not None:
            return sink.report(kind, message, severity=severity, tasks=tasks, sites=sites,
                               **data)
        return self.k.report(kind, message, severity=severity, tasks=tuple(tasks),
                             sites=tuple(sites), **data)


def _noop(*_args: Any) -> None:
    return None


def _fan(handlers: list[Callable[..., Any]]) -> Callable[..., None]:
    """One callable calling each handler in order (unrolled for the common small cases)."""
    if len(handlers) == 2:
        h1, h2 = handlers

        def call2(*args: Any) -> None:
            h1(*args)
            h2(*args)
        return call2
    if len(handlers) == 3:
        g1, g2, g3 = handlers

        def call3(*args: Any) -> None:
            g1(*args)
            g2(*args)
            g3(*args)
        return call3

    def call(*args: Any) -> None:
        for h in handlers:
            h(*args)
    return call


class DetectorSet(Monitor):
    """Several detectors attached as one monitor, each event sent only to those that use it.

    ``stop`` is the lowest severity that stops the run ("warning", "error", "failure" or
    "never"); ``accept`` lists :class:`Accept` rules for findings to drop. The same set can be
    attached to a fresh kernel for each run (its detectors reset on start).
    """

    def __init__(self, detectors: Iterable[Detector], *, accept: Iterable[Accept] = (),
                 stop: str = "error") -> None:
        if stop != "never" and stop not in SEVERITY_RANK:
            raise ValueError(f"stop must be one of {SEVERITIES} or 'never', not {stop!r}")
        self.detectors = list(detectors)
        self.accept = tuple(accept)
        self.stop = stop
        self._stop_rank = 99 if stop == "never" else SEVERITY_RANK[stop]
        self.n_accepted = 0
        self.k: Any = None
        for d in self.detectors:
            d._sink = self
        for ev in EVENTS:
            base = getattr(Monitor, ev)
            hs = [getattr(d, ev) for d in self.detectors if getattr(type(d), ev) is not base]
            setattr(self, ev, _noop if not hs else hs[0] if len(hs) == 1 else _fan(hs))

    def __getitem__(self, name: str) -> Detector:
        for d in self.detectors:
            if d.name == name:
                return d
        raise KeyError(name)

    @property
    def names(self) -> list[str]:
        return [d.name for d in self.detectors]

    def on_start(self, kernel: Any) -> None:
        self.k = kernel
        self.n_accepted = 0
        for d in self.detectors:
            d.on_start(kernel)

    def on_end(self, kernel: Any) -> None:
        for d in self.detectors:
            d.on_end(kernel)

    def report(self, kind: str, message: str, *, severity: str = "error",
               tasks: Sequence[str] = (), sites: Sequence[str] = (), **data: Any) -> Finding | None:
        """Filter, then record a finding on the kernel with this set's stop policy."""
        for r in self.accept:
            if r.matches(kind, sites, message):
                self.n_accepted += 1
                return None
        return self.k.report(kind, message, severity=severity,
                             stop=rank(severity) >= self._stop_rank, tasks=tuple(tasks),
                             sites=tuple(sites), **data)

    def config(self) -> dict[str, Any]:
        """A JSON description that :func:`emu.detectors.from_config` rebuilds this set from."""
        return {"detectors": {d.name: d.options() for d in self.detectors},
                "accept": [a.to_json() for a in self.accept], "stop": self.stop}
