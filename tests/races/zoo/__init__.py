"""The bug zoo: one small firmware-style program per bug class, each with a correct twin.

Each module has ``buggy()`` and ``fixed()`` app_mains, ``UNTIL_MS`` and, where the bug shows in
the program's own results, ``check(kernel)``. :data:`ZOO` says how each bug is found: by the
default detectors ("detect") and by its symptom with detectors off ("manifest", the check or a
kernel finding), with the runs PCT (seed 0, depth 2) needed, measured, and the budget the tests
allow (lead's kernel changes may shift the exact count).
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from types import ModuleType


@dataclass(frozen=True)
class Way:
    """One way a bug is found: detectors on or off, the finding kind, measured runs, budget."""

    detectors: bool
    kind: str
    measured: int
    budget: int


@dataclass(frozen=True)
class Bug:
    """A zoo entry: module name, what the bug is, how it is found."""

    name: str
    what: str
    detect: Way
    manifest: Way | None = None

    @property
    def module(self) -> ModuleType:
        return importlib.import_module(f"tests.races.zoo.{self.name}")

    @property
    def hypothesis_way(self) -> Way:
        """The way the Hypothesis test looks for it: the symptom where there is one."""
        return self.manifest or self.detect


ZOO: tuple[Bug, ...] = (
    Bug("lost_update", "lost update across cores", Way(True, "race", 1, 1),
        Way(False, "check", 279, 1000)),
    Bug("torn_read", "torn read of a multi-field struct", Way(True, "race", 1, 1),
        Way(False, "check", 102, 300)),
    Bug("flag_handoff", "flag hand-off without synchronization", Way(True, "race", 1, 1),
        Way(False, "check", 9, 300)),
    Bug("abba", "AB/BA lock order", Way(True, "lock_order", 1, 1),
        Way(False, "deadlock", 15, 400)),
    Bug("deadlock", "a real deadlock (mutex held while waiting for a notification)",
        Way(True, "deadlock", 32, 100), Way(False, "deadlock", 32, 100)),
    Bug("prio_inversion", "unbounded priority inversion through a binary semaphore",
        Way(True, "priority_inversion", 2, 50)),
    Bug("block_in_critical", "a blocking call inside a critical section",
        Way(True, "misuse", 43, 150), Way(False, "misuse", 43, 150)),
    Bug("lost_notification", "a lost task notification", Way(True, "check", 21, 100),
        Way(False, "check", 21, 100)),
    Bug("queue_overwrite", "a queue-overwrite loss", Way(True, "check", 17, 100),
        Way(False, "check", 17, 100)),
    Bug("deleted_semaphore", "use of a deleted semaphore", Way(True, "race", 1, 1),
        Way(False, "misuse", 2, 50)),
    Bug("deadline_overrun", "a deadline overrun under bus contention",
        Way(True, "deadline_overrun", 35, 100)),
)


def by_name(name: str) -> Bug:
    """The zoo entry called ``name``."""
    for b in ZOO:
        if b.name == name:
            return b
    raise KeyError(name)
