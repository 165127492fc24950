"""Detectors: monitors that turn a run's events into findings (races, lock bugs, timing bugs).

``default_detectors()`` builds the standard set as one monitor for ``Kernel(monitors=[...])``::

    from emu.detectors import default_detectors, Accept
    dets = default_detectors(disable=["lockset"], accept=[Accept("race", "services/x.py:*")],
                             priority_inversion={"threshold_ms": 5})
    k = Kernel(strategy=PCT(1), monitors=[dets]); k.run(app_main, until_ms=100)

The kernel's own findings (crash, misuse, livelock, "every task blocked for ever") need no
detector: they are in ``k.findings`` with severity "failure" whatever is attached.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

from emu.detectors.base import (
    SEVERITIES,
    Accept,
    Detector,
    DetectorSet,
    accepted,
    port_site,
    rank,
)
from emu.detectors.locks import Lockdep, PriorityInversion, WaitForDeadlock, lockdep_set_class
from emu.detectors.races import HappensBefore, Lockset
from emu.detectors.timing import Deadlines, InterruptWatchdog, TaskWatchdog

__all__ = [
    "DETECTORS", "KERNEL_KINDS", "SEVERITIES", "Accept", "Deadlines", "Detector", "DetectorSet",
    "HappensBefore", "InterruptWatchdog", "Lockdep", "Lockset", "PriorityInversion",
    "TaskWatchdog", "WaitForDeadlock", "accepted", "default_detectors", "from_config",
    "lockdep_set_class", "port_site", "rank",
]

#: The standard detectors by switch name, in dispatch order: (class, what it finds).
DETECTORS: dict[str, tuple[type[Detector], str]] = {
    "race": (HappensBefore, "data races by happens-before (vector clocks, FastTrack epochs)"),
    "lockset": (Lockset, "Eraser lockset violations (warnings)"),
    "lockdep": (Lockdep, "lock-order cycles between lock instances; nesting in a named class"),
    "deadlock": (WaitForDeadlock, "wait-for cycles among tasks blocked for ever on mutexes"),
    "priority_inversion": (PriorityInversion, "a high task kept waiting by a lower unrelated one"),
    "task_wdt": (TaskWatchdog, "core 0's idle task starved for 5 s"),
    "int_wdt": (InterruptWatchdog, "interrupts off for more than 300 ms"),
    "deadline": (Deadlines, "xTaskDelayUntil overruns and period checks"),
}

#: Finding kinds the kernel reports itself (always severity "failure").
KERNEL_KINDS = ("crash", "misuse", "deadlock", "livelock")


def default_detectors(*, disable: Iterable[str] = (), accept: Iterable[Accept] = (),
                      stop: str = "error", **options: Mapping[str, Any]) -> DetectorSet:
    """The standard detector set, minus ``disable``; ``options[name]`` are constructor kwargs."""
    off = set(disable)
    unknown = (off | set(options)) - set(DETECTORS)
    if unknown:
        raise ValueError(f"unknown detector(s) {sorted(unknown)}; known: {list(DETECTORS)}")
    dets = [cls(**dict(options.get(name, {}))) for name, (cls, _) in DETECTORS.items()
            if name not in off]
    return DetectorSet(dets, accept=accept, stop=stop)


def from_config(cfg: Mapping[str, Any]) -> DetectorSet:
    """Rebuild a detector set from :meth:`DetectorSet.config` (standard detectors only)."""
    dets = []
    for name, opts in cfg.get("detectors", {}).items():
        if name not in DETECTORS:
            raise ValueError(f"the replay names detector {name!r}, which this version lacks")
        dets.append(DETECTORS[name][0](**opts))
    rules = [Accept(**a) for a in cfg.get("accept", ())]
    return DetectorSet(dets, accept=rules, stop=cfg.get("stop", "error"))
