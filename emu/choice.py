"""Choice points and the strategy interface that answers them.

Every nondeterministic decision of a run goes through ``Kernel.choose(kind, n)``; a strategy
answers with an integer in ``[0, n)``; 0 is the nominal answer. The kernel logs each non-zero
answer as ``(index, kind, answer)``, so a run replays exactly from its log.

Plans and replay files name a choice point by a stable :class:`Point` instead of its global
index: the task, the kind of point and the task's own count of such points (an
:class:`Addresser` computes it as the run goes). A global index shifts whenever an earlier
answer changes the schedule; a task's own n-th scheduling point does not move when another
task is held.
"""

from __future__ import annotations

from typing import Any, NamedTuple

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


class Point(NamedTuple):
    """A choice point's stable address: the ``n``-th choice of ``kind`` made by ``actor``.

    ``actor`` is the task's name (``name#2`` for the second task created with that name,
    ``name@b1`` after the first reboot), ``ISR0``/``ISR1`` in an interrupt, ``a|b`` for an
    "order" choice between core 0's task ``a`` and core 1's task ``b``, and ``boot`` for the
    tick phase. Holding one task does not renumber another's points, so a plan's answers can be
    removed and shortened independently.
    """

    actor: str
    kind: str
    n: int

    def __str__(self) -> str:
        return f"{self.actor}:{self.kind}#{self.n}"


class Addresser:
    """Gives each choice point of one run its :class:`Point`, as the kernel makes it."""

    __slots__ = ("_counts", "_labels", "_pairs", "kernel")

    def __init__(self) -> None:
        self.kernel: Any = None
        self._labels: dict[Any, str] = {}  # task object -> its stable name
        self._pairs: dict[tuple[Any, Any], str] = {}  # (core 0's, core 1's task) -> "a|b"
        self._counts: dict[str, dict[str, int]] = {}  # kind -> actor -> choices so far

    def begin(self, kernel: Any) -> None:
        """Attach to ``kernel`` (at each boot; counts run on over a reboot)."""
        self.kernel = kernel

    def copy(self) -> Addresser:
        """An addresser continuing from this one's counts (a run forked from a snapshot)."""
        a = Addresser()
        a.kernel = self.kernel
        a._labels = dict(self._labels)
        a._pairs = dict(self._pairs)
        a._counts = {kind: dict(c) for kind, c in self._counts.items()}
        return a

    def label(self, task: Any) -> str:
        """The stable name of ``task`` in this run."""
        lab = self._labels.get(task)
        if lab is None:
            lab = self._labels[task] = self._new_label(task)
        return lab

    def _new_label(self, task: Any) -> str:
        if task is None:
            return "kernel"
        k = self.kernel
        boot = getattr(k, "boot_count", 0) if k is not None else 0
        name = task.name
        nth = sum(1 for t in k.tasks if t.name == name and 0 <= t.id < task.id) \
            if k is not None and task.id >= 0 else 0
        return name + (f"#{nth + 1}" if nth else "") + (f"@b{boot}" if boot else "")

    def key(self, kind: str, task: Any) -> tuple[str, str, int]:
        """The address of the choice of ``kind`` being made now, as a plain tuple (equal to
        its :class:`Point`, and cheaper: this runs at every choice of an addressed run)."""
        k = self.kernel
        if kind == "order" and k is not None:
            cores = k.cores
            pair = (cores[0].current, cores[1].current)
            actor = self._pairs.get(pair)
            if actor is None:
                actor = self._pairs[pair] = f"{self.label(pair[0])}|{self.label(pair[1])}"
        elif kind == "tick_phase":
            actor = "boot"
        else:
            if task is None and k is not None:
                task = k.actor
            actor = self._labels.get(task) or self.label(task)
        counts = self._counts.get(kind)
        if counts is None:
            counts = self._counts[kind] = {}
        n = counts.get(actor, 0)
        counts[actor] = n + 1
        return (actor, kind, n)

    def point(self, kind: str, task: Any) -> Point:
        """The :class:`Point` of the choice of ``kind`` being made now."""
        return Point._make(self.key(kind, task))


def point_of(v: Any) -> Point:
    """A :class:`Point` from a ``Point``, ``(actor, kind, n)`` or ``"actor:kind#n"``."""
    if isinstance(v, Point):
        return v
    if isinstance(v, str):
        actor, sep, rest = v.rpartition(":")
        kind, sep2, n = rest.partition("#")
        if not sep or not sep2 or not n.isdigit():
            raise ValueError(f"not a choice point {v!r}: expected 'actor:kind#n'")
        v = (actor, kind, int(n))
    if not (isinstance(v, tuple | list) and len(v) == 3 and isinstance(v[0], str) and
            isinstance(v[1], str) and isinstance(v[2], int) and not isinstance(v[2], bool)
            and v[2] >= 0):
        raise ValueError(f"not a choice point {v!r}: expected (actor, kind, n >= 0)")
    if v[1] not in CHOICE_KINDS:
        raise ValueError(f"not a choice point {v!r}: unknown kind {v[1]!r} (known: "
                         f"{', '.join(CHOICE_KINDS)})")
    return Point(v[0], v[1], v[2])


class PointLog(Strategy):
    """The nominal schedule, noting every choice point's :class:`Point` in order (a map from
    a run's global choice indices to stable addresses)."""

    def __init__(self, max_delay_us: int = 0, addresser: Addresser | None = None) -> None:
        self.max_delay_us = max_delay_us
        self.addresser = addresser if addresser is not None else Addresser()
        self.points: list[Point] = []
        self.indices: list[int] = []

    def begin(self, kernel: Any) -> None:
        self.addresser.begin(kernel)

    def choose(self, kind: str, n: int, task: Any, index: int) -> int:
        self.points.append(Point._make(self.addresser.key(kind, task)))
        self.indices.append(index)
        return 0
