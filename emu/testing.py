"""Hypothesis and pytest integration: draw schedules, run them, report failures with a replay.

::

    from hypothesis import given
    from emu.testing import race_settings, run_schedule, schedules

    @race_settings()
    @given(schedules(app_main, until_ms=20))
    def test_counter_is_exact(schedule):
        run_schedule(app_main, schedule, until_ms=20, check=counter_ok)

``schedules()`` draws a :class:`Schedule`: a short Perturb plan of (choice index, answer) pairs
(and, with ``pct=True``, a PCT seed under it). Hypothesis shrinks a failing plan to fewer,
earlier and smaller perturbations, usually one or two. :func:`run_schedule` raises
:class:`ScheduleFailure` with the finding, the plan and the path of a saved replay file
(``bugbot-emu replay FILE`` repeats it), not only Hypothesis's blob. The reported plan is
1-minimal whatever Hypothesis's shrinker reached: run_schedule drops holds while the run still
fails, so removing any one hold of the reported plan makes it pass.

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
from hypothesis.errors import InvalidArgument

from emu.choice import Strategy
from emu.detectors import Accept, DetectorSet, default_detectors
from emu.errors import Finding
from emu.explore import Check, RunSpec, _replay_of, program_spec
from emu.kernel import Kernel
from emu.strategies import DEFAULT_MAX_DELAY_US, PCT, Perturb

__all__ = [
    "Schedule", "ScheduleFailure", "choice_points", "examples_for", "race_runner", "race_settings",
    "replay_dir", "robot_schedules", "run_schedule", "schedules",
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


class _PlanOverPCT(Strategy):
    """PCT's answers, except at the plan's indices."""

    def __init__(self, plan: Perturb, pct: PCT) -> None:
        self.plan = plan
        self.pct = pct
        self.max_delay_us = plan.max_delay_us

    def begin(self, kernel: Any) -> None:
        self.pct.begin(kernel)

    def choose(self, kind: str, n: int, task: Any, index: int) -> int:
        if index in self.plan.plan:
            return self.plan.choose(kind, n, task, index)
        return self.pct.choose(kind, n, task, index)


@dataclass(frozen=True)
class Schedule:
    """A drawn schedule: perturbations ``(choice index, answer)`` and an optional PCT seed."""

    plan: tuple[tuple[int, int], ...] = ()
    pct_seed: int | None = None
    depth: int = 2
    k: int = 1000
    max_delay_us: int = DEFAULT_MAX_DELAY_US

    def strategy(self) -> Strategy:
        """A fresh strategy object playing this schedule."""
        p = Perturb(self.plan, max_delay_us=self.max_delay_us)
        if self.pct_seed is None:
            return p
        return _PlanOverPCT(p, PCT(self.pct_seed, self.depth, k=self.k,
                                   max_delay_us=self.max_delay_us))

    def __len__(self) -> int:
        return len(self.plan)

    def __str__(self) -> str:
        plan = ", ".join(f"#{i}={a}" for i, a in self.plan) or "nominal"
        return plan if self.pct_seed is None else f"PCT(seed={self.pct_seed}) + {plan}"


_POINTS: dict[tuple[Any, float | None, int], int] = {}


def choice_points(app_main: Callable[[], Any], until_ms: float | None = 1000.0, *,
                  seed: int = 0, max_delay_us: int = DEFAULT_MAX_DELAY_US) -> int:
    """Choice points of the nominal run of ``app_main`` (cached): the range plans index into."""
    key = (app_main, until_ms, seed)
    n = _POINTS.get(key)
    if n is None:
        k = Kernel(seed=seed, strategy=Perturb((), max_delay_us=max_delay_us))
        k.run(app_main, until_ms=until_ms)
        n = _POINTS[key] = max(1, k.n_choices)
    return n


def schedules(app_main: Callable[[], Any] | None = None, *, until_ms: float | None = 1000.0,
              max_perturbations: int = 2, max_index: int | None = None,
              max_delay_us: int = DEFAULT_MAX_DELAY_US, pct: bool = False,
              depth: int = 2) -> st.SearchStrategy[Schedule]:
    """Hypothesis strategy of :class:`Schedule` for ``app_main`` (or indices below max_index).

    Indices range over the nominal run's choice points (measured once per program) unless
    ``max_index`` is given; answers over 1..max_delay_us (clipped per choice). ``pct=True``
    also draws a PCT seed (shrinking towards none). ``app_main`` may be a target such as
    :class:`robot.robot_explore.RobotTarget`: indices then range over its window's choice points.
    """
    if max_index is None:
        if app_main is not None and hasattr(app_main, "choice_points"):
            max_index = app_main.choice_points(max_delay_us=max_delay_us)
        else:
            max_index = choice_points(app_main, until_ms, max_delay_us=max_delay_us) \
                if app_main is not None else 500
    entry = st.tuples(st.integers(0, max(0, max_index - 1)), st.integers(1, max_delay_us))
    plans = st.lists(entry, max_size=max_perturbations, unique_by=lambda e: e[0]).map(
        lambda es: tuple(sorted(es)))
    seeds = st.none() | st.integers(0, 2**32 - 1) if pct else st.none()
    return st.builds(Schedule, plans, seeds, st.just(depth), st.just(max_index),
                     st.just(max_delay_us))


def robot_schedules(target: Any, *, max_perturbations: int = 2, max_index: int | None = None,
                    max_delay_us: int = DEFAULT_MAX_DELAY_US, pct: bool = False,
                    depth: int = 2) -> st.SearchStrategy[Schedule]:
    """Hypothesis strategy of robot schedules: plans over ``target``'s window (indices from T).

    ``target`` is a :class:`robot.robot_explore.RobotTarget`; its nominal window is measured once
    per process (from one boot, kept for the test session) to bound the indices."""
    if not hasattr(target, "choice_points"):
        raise TypeError(f"robot_schedules() needs a RobotTarget, not {target!r}")
    return schedules(target, max_perturbations=max_perturbations, max_index=max_index,
                     max_delay_us=max_delay_us, pct=pct, depth=depth)


# ---------------------------------------------------------------------- running


class ScheduleFailure(AssertionError):
    """A schedule showed a failure; the message names the finding, plan and replay file.

    ``schedule`` is the 1-minimal failing schedule, ``drawn`` the one that was run first."""

    def __init__(self, finding: Finding, schedule: Schedule, replay_path: str | None,
                 kernel: Kernel, drawn: Schedule | None = None) -> None:
        self.finding = finding
        self.schedule = schedule
        self.drawn = drawn if drawn is not None else schedule
        self.replay_path = replay_path
        self.kernel = kernel
        where = f"\nreplay: bugbot-emu replay {replay_path}" if replay_path else ""
        was = f" (minimized from {self.drawn})" if self.drawn != schedule else ""
        super().__init__(f"{finding}\nschedule: {schedule}{was}{where}")


def _one_minimal(spec: RunSpec, schedule: Schedule, k: Kernel,
                 f: Finding) -> tuple[Schedule, Kernel, Finding]:
    """Drop holds while the run still fails, until dropping any one of them makes it pass."""
    changed = True
    while changed and schedule.plan:
        changed = False
        for i in range(len(schedule.plan)):
            fewer = replace(schedule, plan=schedule.plan[:i] + schedule.plan[i + 1:])
            k2, f2 = spec.run(fewer.strategy())
            if f2 is not None:
                schedule, k, f, changed = fewer, k2, f2, True
                break
    return schedule, k, f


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

    On failure the plan is first made 1-minimal (``minimize``; at most a few extra runs, and
    only for failing schedules of two or more holds), then the replay is saved as
    ``<replay_dir>/<test name>.json`` (overwritten by each failing example, so after shrinking
    it holds the minimal one). ``app_main`` may be a :class:`robot.robot_explore.RobotTarget`:
    the schedule then runs in its window, forked from one boot kept for this process (the
    exception's ``kernel`` is None: the run was in a child; nothing is minimized).
    """
    if hasattr(app_main, "run_schedule"):
        return app_main.run_schedule(schedule, detectors=detectors, accept=accept,
                                     fail_on=fail_on, replay_dir=replay_dir, name=name)
    accept = tuple(accept)
    if detectors == "default":
        detectors = default_detectors(accept=accept)
    elif isinstance(detectors, str):
        raise ValueError(f"detectors must be 'default', a DetectorSet or None, not {detectors!r}")
    spec = RunSpec(app_main, until_ms, seed, detectors, check, fail_on, accept,
                   schedule.max_delay_us)
    k, f = spec.run(schedule.strategy())
    if f is None:
        return k
    drawn = schedule
    if minimize and len(schedule) > 1:
        schedule, k, f = _one_minimal(spec, schedule, k, f)
    path = None
    if replay_dir != "":
        rep = _replay_of(spec, k, f, program or program_spec(app_main), app_main, detectors,
                         "hypothesis", 1)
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
