"""Hypothesis and pytest integration: draw schedules, run them, report failures with a replay.

::

    from hypothesis import given
    from emu.testing import race_settings, run_schedule, schedules

    @race_settings()
    @given(schedules(app_main, until_ms=20))
    def test_counter_is_exact(schedule):
        run_schedule(app_main, schedule, until_ms=20, check=counter_ok)

``schedules()`` draws a :class:`Schedule`: a short plan of ``(Point, answer)`` entries, each
naming a choice point stably (:class:`emu.choice.Point`: the task, the kind of point, the
task's own n-th such point) and, in about half the examples, a seeded Random or focus strategy
under it. Hypothesis shrinks the plan's entries independently (fewer, earlier, shorter: removing
one does not move another) and shrinks towards no seeded strategy. :func:`run_schedule` raises
:class:`ScheduleFailure` with the finding, the plan and the path of a saved replay file
(``bugbot-emu replay FILE`` repeats it), not only Hypothesis's blob. The reported plan is
1-minimal whatever Hypothesis's shrinker reached: run_schedule delta-debugs the failing run's
own answers, so removing any one answer of the reported plan makes it pass.

Profiles: "ci" (derandomized, no example database; the default) and "dev" (random, with a
database); the ``BUGBOT_HYPOTHESIS_PROFILE`` environment variable picks one.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Callable, Iterable
from dataclasses import dataclass, replace
from functools import partial
from typing import Any

from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.control import current_build_context, currently_in_test_context
from hypothesis.errors import InvalidArgument

from emu.choice import Addresser, Point, PointLog, Strategy, point_of
from emu.detectors import Accept, DetectorSet, default_detectors
from emu.errors import Finding
from emu.explore import Check, RunSpec, _replay_of, minimize, program_spec, same_failure
from emu.focus import InteractionProfile
from emu.kernel import Kernel
from emu.strategies import DEFAULT_MAX_DELAY_US, PCT, Perturb, Plan, Random

__all__ = [
    "NominalPoints", "Schedule", "ScheduleFailure", "choice_points", "examples_for",
    "nominal_points", "race_runner", "race_settings", "replay_dir", "robot_schedules",
    "run_schedule", "schedules",
]

_HC = [HealthCheck.too_slow, HealthCheck.data_too_large]
PROFILES: dict[str, dict[str, Any]] = {
    "ci": {"derandomize": True, "database": None, "deadline": None, "max_examples": 200,
           "print_blob": True, "suppress_health_check": _HC},
    "dev": {"deadline": None, "max_examples": 300, "suppress_health_check": _HC},
}
for _name, _kw in PROFILES.items():
    try:
        settings.get_profile(_name)
    except InvalidArgument:
        settings.register_profile(_name, **_kw)


def active_profile() -> str:
    """The profile race tests use: $BUGBOT_HYPOTHESIS_PROFILE, else "ci" (deterministic).

    "dev" (random draws, an example database) is opt-in, so a plain test run is the same
    run every time."""
    return os.environ.get("BUGBOT_HYPOTHESIS_PROFILE") or "ci"


def examples_for(hit_rate: float, confidence: float = 0.95) -> int:
    """Schedules needed to show, with ``confidence``, a bug one schedule in ``1/hit_rate``
    shows: ``ln(1 - confidence) / ln(1 - hit_rate)``, rounded up."""
    if not 0 < hit_rate < 1 or not 0 < confidence < 1:
        raise ValueError(f"hit_rate and confidence must be in (0, 1), not {hit_rate!r} and "
                         f"{confidence!r}")
    return math.ceil(math.log(1 - confidence) / math.log(1 - hit_rate))


def race_settings(hit_rate: float | None = None, confidence: float = 0.95,
                  **overrides: Any) -> settings:
    """Settings for a race test: the active profile's values plus ``overrides``.

    ``hit_rate``: the smallest fraction of schedules the test must be able to catch a bug in;
    it raises ``max_examples`` to :func:`examples_for` (the profile's 200 examples catch a 1.8 %
    bug with 97 % confidence, a 0.2 % one with 33 %)."""
    kw = dict(PROFILES[active_profile()])
    if hit_rate is not None:
        kw["max_examples"] = max(kw["max_examples"], examples_for(hit_rate, confidence))
    kw.update(overrides)
    return settings(**kw)


# ---------------------------------------------------------------------- schedules

#: What a drawn schedule may run under its plan (besides the nominal schedule).
UNDER = ("pct", "focus", "random")


@dataclass(frozen=True)
class Schedule:
    """A drawn schedule: answers at stable choice points over a nominal or seeded schedule.

    ``plan`` holds ``(Point, answer)`` entries (:class:`emu.choice.Point`: a task's own n-th
    choice of a kind; a bare ``int`` is a global choice index, the low-level form). With a
    ``seed``, the strategy ``under`` ("pct", "focus" with ``points``, or "random") answers
    every choice the plan does not, and ``batch`` > 1 makes the schedule that many runs, with
    seeds ``seed``, ``seed + 1``, ... (:func:`run_schedule` stops at the first that fails)."""

    plan: tuple[tuple[Any, int], ...] = ()
    seed: int | None = None
    under: str = "pct"
    depth: int = 2
    k: int = 1000
    max_delay_us: int = DEFAULT_MAX_DELAY_US
    points: tuple[int, ...] = ()
    batch: int = 1

    def __post_init__(self) -> None:
        if not isinstance(self.batch, int) or self.batch < 1:
            raise ValueError(f"Schedule.batch must be an integer >= 1, not {self.batch!r}")
        if self.under not in UNDER:
            raise ValueError(f"Schedule.under must be one of {', '.join(UNDER)}, not "
                             f"{self.under!r}")
        object.__setattr__(self, "plan", tuple(
            (i if isinstance(i, int) and not isinstance(i, bool) else point_of(i), a)
            for i, a in self.plan))

    def under_strategy(self) -> Strategy | None:
        """A fresh strategy for the choices the plan leaves open (None: nominal)."""
        if self.seed is None:
            return None
        if self.under == "random":
            return Random(self.seed, max_delay_us=self.max_delay_us)
        return PCT(self.seed, self.depth, k=self.k, max_delay_us=self.max_delay_us,
                   points=self.points if self.under == "focus" else None)

    def strategy(self, addresser: Addresser | None = None) -> Plan:
        """A fresh strategy playing this schedule (logging its answers by point)."""
        by_index = [(i, a) for i, a in self.plan if isinstance(i, int)]
        under = self.under_strategy()
        if by_index:
            under = _IndexOver(Perturb(by_index, max_delay_us=self.max_delay_us), under)
        return Plan([(p, a) for p, a in self.plan if not isinstance(p, int)], under=under,
                    max_delay_us=self.max_delay_us, addresser=addresser)

    def runs(self) -> list[Schedule]:
        """The single-run schedules this one stands for (``batch`` seeds, else itself)."""
        if self.seed is None or self.batch == 1:
            return [self]
        return [replace(self, seed=(self.seed + i) % 2**32, batch=1) for i in range(self.batch)]

    def __len__(self) -> int:
        return len(self.plan)

    def __str__(self) -> str:
        plan = ", ".join(f"#{p}={a}" if isinstance(p, int) else f"{p}={a}"
                         for p, a in self.plan) or "nominal"
        if self.seed is None:
            return plan
        seeds = f"seeds {self.seed}..{self.seed + self.batch - 1}" if self.batch > 1 \
            else f"seed={self.seed}"
        return f"{self.under}({seeds}) + {plan}"


class _IndexOver(Strategy):
    """A global-index Perturb plan over another strategy (or the nominal schedule)."""

    def __init__(self, plan: Perturb, under: Strategy | None) -> None:
        self.plan = plan
        self.under = under
        self.max_delay_us = plan.max_delay_us

    def begin(self, kernel: Any) -> None:
        if self.under is not None:
            self.under.begin(kernel)

    def choose(self, kind: str, n: int, task: Any, index: int) -> int:
        if index in self.plan.plan or self.under is None:
            return self.plan.choose(kind, n, task, index)
        return self.under.choose(kind, n, task, index)


@dataclass(frozen=True)
class NominalPoints:
    """The nominal run's choice points: every :class:`Point` in order, and the focus ones
    (before an operation on an object two or more tasks use, :mod:`emu.focus`) with their
    global indices."""

    points: tuple[Point, ...]
    focus: tuple[Point, ...]
    focus_indices: tuple[int, ...]


_POINTS: dict[tuple[Any, float | None, int, int], NominalPoints] = {}


def nominal_points(app_main: Callable[[], Any], until_ms: float | None = 1000.0, *,
                   seed: int = 0, max_delay_us: int = DEFAULT_MAX_DELAY_US) -> NominalPoints:
    """The choice points of the nominal run of ``app_main`` (measured once per process)."""
    key = (app_main, until_ms, seed, max_delay_us)
    got = _POINTS.get(key)
    if got is None:
        log = PointLog(max_delay_us)
        prof = InteractionProfile()
        k = Kernel(seed=seed, strategy=log, monitors=[prof])
        k.run(app_main, until_ms=until_ms)
        at = dict(zip(log.indices, log.points, strict=True))
        fi = tuple(i for i in prof.points() if i in at)
        got = _POINTS[key] = NominalPoints(tuple(log.points), tuple(at[i] for i in fi), fi)
    return got


def choice_points(app_main: Callable[[], Any], until_ms: float | None = 1000.0, *,
                  seed: int = 0, max_delay_us: int = DEFAULT_MAX_DELAY_US) -> int:
    """How many choice points the nominal run of ``app_main`` has (cached)."""
    return max(1, len(nominal_points(app_main, until_ms, seed=seed,
                                     max_delay_us=max_delay_us).points))


#: Choice points one seeded example may spend (its runs: ``batch`` = this / the nominal run's
#: choice points, 1..MAX_BATCH): a cheap program gets more schedules per example.
BATCH_POINTS = 2000
MAX_BATCH = 8


def batch_for(k: int) -> int:
    """Runs per seeded example for a program of ``k`` choice points (deterministic)."""
    return max(1, min(MAX_BATCH, BATCH_POINTS // max(1, k)))


def schedules(app_main: Callable[[], Any] | None = None, *, until_ms: float | None = 1000.0,
              max_perturbations: int = 2, max_index: int | None = None,
              max_delay_us: int = DEFAULT_MAX_DELAY_US, pct: bool = False, depth: int = 2,
              mix: bool = True, batch: int | None = None) -> st.SearchStrategy[Schedule]:
    """Hypothesis strategy of :class:`Schedule` for ``app_main``.

    Each entry names a choice point of the nominal run (measured once per process): with even
    odds one before an operation on an object two or more tasks use (the focus points, where
    races are), else any; its answer is in 1..max_delay_us (clipped per choice). ``mix``
    (default): about half the examples also run a seeded strategy under the plan, "random"
    or "focus" (PCT over the focus points), each as ``batch`` runs of consecutive seeds
    (default :func:`batch_for` the nominal run's choice points: up to 8 for a small program,
    1 for a large one), so a rare bug is met by whole perturbed schedules too; the example
    shrinks to no strategy, fewer entries, earlier points and shorter holds, and
    :func:`run_schedule` reports a 1-minimal plan of points either way. ``pct=True`` draws
    PCT seeds (and the focus kind) as the strategy under the plan. Without ``app_main`` (or
    with ``max_index``) entries are global choice indices below ``max_index`` (low-level).
    ``app_main`` may be a target such as :class:`robot.robot_explore.RobotTarget`: points
    then range over its window.
    """
    holds = st.integers(1, max_delay_us)
    nom: NominalPoints | None = None
    if max_index is None and app_main is not None:
        if hasattr(app_main, "nominal_points"):
            nom = app_main.nominal_points(max_delay_us=max_delay_us)
        else:
            nom = nominal_points(app_main, until_ms, max_delay_us=max_delay_us)
    if nom is None or not nom.points:
        top = max_index if max_index is not None else 500
        where: st.SearchStrategy[Any] = st.integers(0, max(0, top - 1))
        k, focus_idx = max(1, top), ()
    else:
        where = st.sampled_from(nom.points)
        if nom.focus:
            where = st.sampled_from(nom.focus) | where
        k, focus_idx = len(nom.points), nom.focus_indices
    plans = st.lists(st.tuples(where, holds), max_size=max_perturbations,
                     unique_by=lambda e: e[0]).map(lambda es: tuple(sorted(es, key=_order)))
    kinds = ["random", "focus"] if focus_idx else ["random"]
    if pct:
        kinds = ["pct"] + kinds
    unders: st.SearchStrategy[Any] = st.just((None, "pct"))
    if pct or mix:
        seeded = st.tuples(st.integers(0, 2**32 - 1), st.sampled_from(kinds))
        unders = unders | seeded if pct else st.one_of(unders, unders, seeded)
    runs = batch if batch is not None else batch_for(k)
    return st.builds(lambda plan, u: Schedule(plan, u[0], u[1], depth, k, max_delay_us,
                                              focus_idx, runs if u[0] is not None else 1),
                     plans, unders)


def _order(e: tuple[Any, int]) -> tuple:
    p = e[0]
    return (0, p, "", 0) if isinstance(p, int) else (1, 0, p.actor + ":" + p.kind, p.n)


def robot_schedules(target: Any, *, max_perturbations: int = 2, max_index: int | None = None,
                    max_delay_us: int = DEFAULT_MAX_DELAY_US, pct: bool = False,
                    depth: int = 2, mix: bool = False,
                    batch: int | None = None) -> st.SearchStrategy[Schedule]:
    """Hypothesis strategy of robot schedules: plans over ``target``'s window.

    ``target`` is a :class:`robot.robot_explore.RobotTarget`; its nominal window is measured
    once per process (from one boot, kept for the test session) for the points. Unlike
    :func:`schedules`, ``mix`` is off by default: a robot window costs a hundred program runs,
    and a failing seeded window is minimized through many more."""
    if not hasattr(target, "nominal_points"):
        raise TypeError(f"robot_schedules() needs a RobotTarget, not {target!r}")
    return schedules(target, max_perturbations=max_perturbations, max_index=max_index,
                     max_delay_us=max_delay_us, pct=pct, depth=depth, mix=mix, batch=batch)


# ---------------------------------------------------------------------- running


class ScheduleFailure(AssertionError):
    """A schedule showed a failure; the message names the finding, plan and replay file.

    ``schedule`` is the 1-minimal failing schedule, ``drawn`` the one that was run first."""

    def __init__(self, finding: Finding, schedule: Schedule, replay_path: str | None,
                 kernel: Kernel | None, drawn: Schedule | None = None) -> None:
        self.finding = finding
        self.schedule = schedule
        self.drawn = drawn if drawn is not None else schedule
        self.replay_path = replay_path
        self.kernel = kernel
        where = f"\nreplay: bugbot-emu replay {replay_path}" if replay_path else ""
        was = f" (minimized from {self.drawn})" if self.drawn != schedule else ""
        super().__init__(f"{finding}\nschedule: {schedule}{was}{where}")


def _one_minimal(spec: RunSpec, schedule: Schedule, log: list[tuple[Point, int]],
                 f: Finding) -> Schedule:
    """A 1-minimal plan of points showing ``f``: the run's own answers, delta-debugged (each
    kept answer shortened where it came from a seeded strategy)."""
    shorten = schedule.seed is not None
    got, _ = minimize(spec, log, f, shorten=shorten, max_runs=400 if shorten else 100)
    return Schedule(tuple(sorted(got, key=_order)), max_delay_us=schedule.max_delay_us)


def searching() -> bool:
    """Whether this runs inside a Hypothesis test's search or shrink, not its final run (the
    example Hypothesis reports): minimizing and saving a replay wait for that one."""
    if not currently_in_test_context():
        return False
    return not current_build_context().is_final


def _default_replay_dir() -> str:
    return os.environ.get("BUGBOT_REPLAY_DIR") or os.path.join(".bugbot", "replays")


def _test_name(app_main: Any) -> str:
    cur = os.environ.get("PYTEST_CURRENT_TEST", "")
    name = cur.split(" ")[0].split("::")[-1] if cur else getattr(app_main, "__name__", "run")
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name)[:120] or "run"


def run_schedule(app_main: Callable[[], Any], schedule: Schedule, *,
                 until_ms: float | None = 1000.0, check: Check | None = None,
                 detectors: DetectorSet | str | None = "default", accept: Iterable[Accept] = (),
                 fail_on: str = "error", seed: int = 0, replay_dir: str | None = None,
                 name: str | None = None, program: str | None = None,
                 minimize: bool = True) -> Kernel:
    """Run ``app_main`` under ``schedule``; raise :class:`ScheduleFailure` if it fails.

    On failure the schedule is first reduced (``minimize``) to a 1-minimal plan of stable
    points: the failing run's own non-nominal answers (the drawn plan's, and any seeded
    strategy's under it), delta-debugged so that dropping any one makes the run pass. Then the
    replay is saved as ``<replay_dir>/<test name>.json``. Inside a Hypothesis test both wait
    for the example Hypothesis reports (its final run, :func:`searching`), so its search and
    shrinking cost no extra runs. ``app_main`` may be a
    :class:`robot.robot_explore.RobotTarget`: the schedule then runs in its window, forked
    from one boot kept for this process (the exception's ``kernel`` is None: the run was in a
    child).
    """
    if hasattr(app_main, "run_schedule"):
        return app_main.run_schedule(schedule, detectors=detectors, accept=accept,
                                     fail_on=fail_on, replay_dir=replay_dir, name=name,
                                     minimize=minimize)
    accept = tuple(accept)
    if detectors == "default":
        detectors = default_detectors(accept=accept)
    elif isinstance(detectors, str):
        raise ValueError(f"detectors must be 'default', a DetectorSet or None, not {detectors!r}")
    spec = RunSpec(app_main, until_ms, seed, detectors, check, fail_on, accept,
                   schedule.max_delay_us)
    drawn = schedule
    for schedule in drawn.runs():
        strat = schedule.strategy()
        k, f = spec.run(strat)
        if f is not None:
            break
    else:
        return k
    log = strat.log
    if searching():
        raise ScheduleFailure(f, schedule, None, k, drawn)
    if minimize and (schedule.seed is not None or len(log) > 1 or
                     any(isinstance(p, int) for p, _ in schedule.plan)):
        small = _one_minimal(spec, schedule, log, f)
        strat2 = small.strategy()
        k2, f2 = spec.run(strat2)
        if same_failure(f, f2):
            schedule, k, f, log = small, k2, f2, strat2.log
    path = None
    if replay_dir != "":
        rep = _replay_of(spec, k, f, log, program or program_spec(app_main), app_main,
                         detectors, "hypothesis", 1)
        path = rep.save(os.path.join(replay_dir or _default_replay_dir(),
                                     (name or _test_name(app_main)) + ".json"))
    raise ScheduleFailure(f, schedule, path, k, drawn)


def fails(app_main: Callable[[], Any], schedule: Schedule, **kw: Any) -> bool:
    """Whether ``schedule`` fails (for ``hypothesis.find`` and measurements; saves nothing)."""
    try:
        run_schedule(app_main, schedule, replay_dir="", minimize=False, **kw)
    except ScheduleFailure:
        return True
    return False


# ---------------------------------------------------------------------- pytest fixtures

try:
    import pytest
except ImportError:  # pragma: no cover - pytest is a test dependency
    pytest = None  # type: ignore[assignment]

if pytest is not None:
    @pytest.fixture(scope="session")
    def replay_dir(tmp_path_factory: Any) -> str:
        """Where race tests save replay files: $BUGBOT_REPLAY_DIR or a session temp dir."""
        env = os.environ.get("BUGBOT_REPLAY_DIR")
        return env if env else str(tmp_path_factory.mktemp("replays"))

    @pytest.fixture
    def race_runner(replay_dir: str) -> Callable[..., Kernel]:
        """:func:`run_schedule` saving its replay files in :func:`replay_dir`."""
        return partial(run_schedule, replay_dir=replay_dir)
