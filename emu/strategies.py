"""Schedule strategies: who answers the kernel's choice points, and so which schedule runs.

* :class:`Random` — every choice drawn at random (delays at a small rate).
* :class:`PCT` — probabilistic concurrency testing (Burckhardt et al., ASPLOS 2010) adapted to
  two cores in virtual time; see the class for the depth-d guarantee as it holds here.
* :class:`Plan` — the nominal schedule (or another strategy's) except at a few listed choice
  points, each named by its stable :class:`emu.choice.Point` (task, kind, the task's own n-th
  such point): the form Hypothesis draws and shrinks, minimization reduces and replay files
  hold. Any strategy run under ``Plan((), under=s)`` logs its answers by point.
* :class:`Perturb` — the nominal schedule except at listed *global* choice indices (a
  low-level tool: an index names a different point as soon as an earlier answer changes).
* :class:`Replay` — answers from a kernel's ``choice_log`` (global indices), noting any
  divergence: the run as recorded, for version-1 replay files.

Every strategy answers a choice point ``choose(kind, n, task, index)`` with ``0 <= a < n``; 0 is
the nominal answer. ``index`` counts every choice of the run; a :class:`emu.choice.Point` counts
only one task's own choices of one kind, so holding task A does not renumber task B's points.
"""

from __future__ import annotations

import random
from collections.abc import Iterable, Sequence
from typing import Any

from emu.choice import Addresser, Nominal, Point, Strategy, point_of

__all__ = [
    "DEFAULT_MAX_DELAY_US", "Nominal", "PCT", "Perturb", "Plan", "Random", "Replay", "delay_ladder",
    "pct_bound",
]

#: Default largest hold (µs) at a scheduling point: long against the µs-scale gaps between the
#: accesses of a port's critical paths, short against its ms-scale periods.
DEFAULT_MAX_DELAY_US = 1000


def delay_ladder(max_delay_us: int) -> tuple[int, ...]:
    """The geometric holds 1, 2, 4, ... up to ``max_delay_us`` (inclusive) that PCT draws from."""
    out = []
    d = 1
    while d < max_delay_us:
        out.append(d)
        d *= 2
    out.append(max(1, max_delay_us))
    return tuple(out)


def pct_bound(n_tasks: int, k: int, depth: int, max_delay_us: int = DEFAULT_MAX_DELAY_US) -> float:
    """PCT's guaranteed chance of finding a depth-``depth`` bug in one run (see :class:`PCT`)."""
    ladder = len(delay_ladder(max_delay_us))
    return 1.0 / (max(1, n_tasks) * (max(1, k) * ladder) ** max(0, depth - 1))


class Random(Strategy):
    """Uniformly random answers; a delay is offered at rate ``p_delay`` with a random length."""

    def __init__(self, seed: int = 0, *, p_delay: float = 0.05,
                 max_delay_us: int = DEFAULT_MAX_DELAY_US) -> None:
        self.seed = seed
        self.p_delay = p_delay
        self.max_delay_us = max_delay_us
        self._r = random.Random(f"random:{seed}")

    def choose(self, kind: str, n: int, task: Any, index: int) -> int:
        r = self._r
        if kind == "delay":
            if r.random() >= self.p_delay:
                return 0
            return min(n - 1, r.choice(delay_ladder(n - 1)))
        return r.randrange(n)

    def __repr__(self) -> str:
        return f"Random(seed={self.seed})"


class PCT(Strategy):
    """Probabilistic concurrency testing over the kernel's choice points.

    Classic PCT gives each thread a random priority, runs the highest-priority enabled thread,
    and at ``d - 1`` random steps lowers the running thread below all others; a bug of depth
    *d* (one needing *d* ordering constraints) is then found with probability at least
    ``1 / (n k^(d-1))`` per run, for *n* threads and *k* steps.

    Here the FreeRTOS scheduler picks what runs on each core, and both cores advance in virtual
    time, so the two PCT levers become:

    * **initial priorities** — each task gets a random PCT rank when first seen; when both cores
      are runnable at the same instant ("order"), the core whose task ranks higher goes first,
      and a released spinlock ("spin") goes to the spinner except at a change point (the chip
      decides it, not a task's rank; the kernel bounds how often the releaser takes it back);
    * **change points** — ``depth - 1`` choice indices drawn uniformly from ``[0, k)``. At a
      change point that is a scheduling point ("delay") the running task is held for a hold
      drawn from :func:`delay_ladder` (so the other core runs ahead, as if the task had dropped
      below it) and its rank drops below every other task; at any other kind of choice the
      answer is drawn uniformly from the non-nominal ones.

    **Guarantee in this setting.** Let *k* bound the number of choice points of a run (explore
    measures it on the nominal run), *L* = ``len(delay_ladder(max_delay_us))`` and *n* the
    number of tasks. Call a bug depth *d* if some schedule exposes it that is nominal except for
    the initial ranks and ``d - 1`` holds at indices ``i_1 < ... < i_{d-1}`` (each index counted
    in the run perturbed at the earlier ones), the *j*-th hold exposing it for any length in a
    window ``[a_j, b_j]`` with ``b_j >= 2 a_j`` and ``a_j <= max_delay_us``. Every such window
    holds a ladder value. The run before ``i_1`` is the nominal one (every answer there is
    nominal or rank-determined), so it reaches ``i_1`` as the exposing schedule does; it is
    chosen with probability ``1/k``, with a good hold with probability ``>= 1/L``; by induction
    the same holds for each later change point in the (deterministic) perturbed run. The ranks
    that order same-instant ties are right with probability ``>= 1/n`` (only the relative rank
    of the tasks in the ties matters). Hence one run finds it with probability at least::

        P >= 1 / (n * (k * L) ** (d - 1))          # pct_bound(n, k, d, max_delay_us)

    and *R* runs miss it with probability at most ``(1 - P) ** R``. Bugs that need no hold
    (depth 1: a rank order) are found with probability ``>= 1/n``. The bound is loose: many
    indices and most hold lengths expose a typical race (see ``bench/explore_bench.py``).
    """

    def __init__(self, seed: int = 0, depth: int = 2, *, k: int = 1000,
                 max_delay_us: int = DEFAULT_MAX_DELAY_US,
                 points: Sequence[int] | None = None) -> None:
        if depth < 1:
            raise ValueError(f"PCT depth must be >= 1, not {depth}")
        self.seed = seed
        self.depth = depth
        self.k = max(1, int(k))
        self.max_delay_us = max_delay_us
        #: focus indices: each change point falls among them with even odds, else anywhere
        #: in [0, k) (a timing bug may need a hold where no shared object is touched)
        self.points = tuple(points) if points else None
        tag = f":{len(self.points)}" if self.points else ""
        self._r = random.Random(f"pct:{seed}:{depth}:{self.k}{tag}")
        self._ladder = delay_ladder(max_delay_us)
        self.change_points: dict[int, int] = {}
        for j in range(min(depth - 1, self.k)):
            i = self._change_point()
            while i in self.change_points:
                i = self._change_point()
            self.change_points[i] = j
        self._rank: dict[int, float] = {}
        self._low = 0.0
        self._kernel: Any = None

    def _change_point(self) -> int:
        r = self._r
        if self.points and r.random() < 0.5:
            return self.points[r.randrange(len(self.points))]
        return r.randrange(self.k)

    def begin(self, kernel: Any) -> None:
        self._kernel = kernel

    def _rank_of(self, task: Any) -> float:
        if task is None:
            return -1e9
        r = self._rank.get(task.id)
        if r is None:
            r = self._rank[task.id] = 1.0 + self._r.random()
        return r

    def choose(self, kind: str, n: int, task: Any, index: int) -> int:
        cp = self.change_points.get(index)
        if kind == "delay":
            if cp is None:
                return 0
            self._low -= 1.0
            if task is not None:
                self._rank[task.id] = self._low
            return min(n - 1, self._r.choice(self._ladder))
        if cp is not None:
            return 1 + self._r.randrange(n - 1)
        k = self._kernel
        if kind == "order" and k is not None:
            c0, c1 = k.cores[0].current, k.cores[1].current
            return 1 if self._rank_of(c1) > self._rank_of(c0) else 0
        return 0  # "spin": who wins a released spinlock is the chip's, not a task rank

    def __repr__(self) -> str:
        return f"PCT(seed={self.seed}, depth={self.depth}, k={self.k})"


class Plan(Strategy):
    """Answers at stable choice points ``[(Point, answer), ...]``; elsewhere ``under``'s (or 0).

    Every choice is addressed (:class:`emu.choice.Addresser`) and each non-zero answer logged in
    ``log`` as ``(Point, answer)``, so ``Plan((), under=s)`` records any strategy's run in the
    form that replays it. ``hits`` lists the plan's own entries as reached. A drawn plan clips
    an answer too large for its choice to ``n - 1``; a ``strict`` plan (a replay) instead notes
    the divergence in ``diverged`` and answers 0, and :meth:`verify` checks every entry was
    reached. ``addresser`` continues another run's counts (a schedule forked from a snapshot).
    """

    def __init__(self, plan: Iterable[tuple[Any, int]] = (), *, under: Strategy | None = None,
                 max_delay_us: int = DEFAULT_MAX_DELAY_US, strict: bool = False,
                 addresser: Addresser | None = None) -> None:
        self.plan: dict[Point, int] = {}
        for p, a in plan:
            if isinstance(a, bool) or not isinstance(a, int) or a < 0:
                raise ValueError(f"plan answer for {p} must be an integer >= 0, not {a!r}")
            if a > 0:
                self.plan[point_of(p)] = a
        self.under = under
        self.strict = strict
        mx = under.max_delay_us if under is not None else max_delay_us
        if strict:
            mx = max([mx] + [a for p, a in self.plan.items() if p.kind == "delay"])
        self.max_delay_us = mx
        self.addresser = addresser if addresser is not None else Addresser()
        self.log: list[tuple[Point, int]] = []
        self.hits: list[tuple[Point, int]] = []
        self.diverged: str | None = None

    def begin(self, kernel: Any) -> None:
        self.addresser.begin(kernel)
        if self.under is not None:
            self.under.begin(kernel)

    def choose(self, kind: str, n: int, task: Any, index: int) -> int:
        p = self.addresser.key(kind, task)  # a plain tuple: equal to its Point, and cheaper
        a = self.plan.get(p)  # type: ignore[call-overload]
        if a is None:
            a = self.under.choose(kind, n, task, index) if self.under is not None else 0
            if a:
                self.log.append((Point._make(p), a))
            return a
        if a >= n:
            if self.strict:
                if self.diverged is None:
                    self.diverged = (f"choice {Point._make(p)}: the plan says {a}, the run "
                                     f"offers {n} options")
                return 0
            a = n - 1
        pt = Point._make(p)
        self.hits.append((pt, a))
        self.log.append((pt, a))
        return a

    def verify(self) -> None:
        """Raise :class:`Divergence` unless every entry was reached with an answer that fits."""
        if self.diverged is None and len(self.hits) != len(self.plan):
            seen = {p for p, _ in self.hits}
            missing = [str(p) for p in self.plan if p not in seen]
            self.diverged = (f"the run reached {len(self.plan) - len(missing)} of the "
                             f"{len(self.plan)} planned choices (not {', '.join(missing[:3])}"
                             f"{', ...' if len(missing) > 3 else ''})")
        if self.diverged is not None:
            raise Divergence(self.diverged)

    def __repr__(self) -> str:
        entries = ", ".join(f"{p}={a}" for p, a in self.plan.items())
        under = f", under={self.under!r}" if self.under is not None else ""
        return f"Plan([{entries}]{under})"


class Perturb(Strategy):
    """The nominal schedule except at the listed choice indices: ``[(index, answer), ...]``.

    An answer too large for its choice is clipped to ``n - 1`` (so any drawn plan is valid);
    ``hits`` records which entries were reached, as ``(index, kind, answer)``.
    """

    def __init__(self, plan: Iterable[tuple[int, int]] = (), *,
                 max_delay_us: int = DEFAULT_MAX_DELAY_US) -> None:
        self.plan: dict[int, int] = {}
        for i, a in plan:
            if a > 0:
                self.plan[int(i)] = int(a)
        self.max_delay_us = max_delay_us
        self.hits: list[tuple[int, str, int]] = []

    def choose(self, kind: str, n: int, task: Any, index: int) -> int:
        a = self.plan.get(index)
        if a is None:
            return 0
        a = min(a, n - 1)
        self.hits.append((index, kind, a))
        return a

    def __repr__(self) -> str:
        return f"Perturb({sorted(self.plan.items())})"


class Divergence(Exception):
    """A replayed run did not follow its log (the program or the kernel changed)."""


class Replay(Strategy):
    """Answers from a choice log ``[(index, kind, answer), ...]``; 0 everywhere else.

    ``diverged`` is set (and the answer made nominal) when a logged index is reached with another
    kind of choice or an answer out of range; :meth:`verify` also checks every entry was reached.
    """

    def __init__(self, log: Sequence[Sequence[Any]], *,
                 max_delay_us: int = DEFAULT_MAX_DELAY_US) -> None:
        self.log = [(int(i), str(kind), int(a)) for i, kind, a in log]
        self._answers = {i: (kind, a) for i, kind, a in self.log}
        self.max_delay_us = max(max_delay_us, max(
            (a for _, kind, a in self.log if kind == "delay"), default=0))
        self.reached = 0
        self.diverged: str | None = None

    def choose(self, kind: str, n: int, task: Any, index: int) -> int:
        e = self._answers.get(index)
        if e is None:
            return 0
        want, a = e
        self.reached += 1
        if want != kind or not 0 < a < n:
            if self.diverged is None:
                self.diverged = (f"choice {index}: the log says {want}={a}, the run offers a "
                                 f"{kind} choice with {n} options")
            return 0
        return a

    def verify(self) -> None:
        """Raise :class:`Divergence` unless the run followed the whole log."""
        if self.diverged is None and self.reached != len(self.log):
            self.diverged = (f"the run reached {self.reached} of the {len(self.log)} logged "
                             f"choices")
        if self.diverged is not None:
            raise Divergence(self.diverged)

    def __repr__(self) -> str:
        return f"Replay({len(self.log)} answers)"
