"""The whole robot as an exploration target: boot once, fork a child per schedule.

::

    from emu.explore import explore
    from robot.robot_explore import RobotTarget
    robot = RobotTarget(after_ms=4000, window_ms=500)        # the default scenario, faithful
    res = explore(robot, runs=200, accept=["known"], jobs=2)  # the hazards whose fix is off
    print(res)                                                # and what was accepted

A robot schedule is the nominal boot up to ``after_ms`` followed by a window of ``window_ms``
in which a strategy answers the choice points; its indices are counted from the window's first
choice (rebased), so PCT's change points land in the window. Plans, minimized schedules and
replay files name choice points by :class:`emu.choice.Point` (a task's own n-th choice of a
kind), counted from boot: the boot runs under an addressing :class:`emu.strategies.Plan` and
the window's strategy continues its counts, so a point means the same from a snapshot and
from scratch. Detectors,
extra monitors and the strategy's random streams are made when the window starts; a check
``check(robot)`` judges the robot after it.

With ``snapshot="fork"`` (the default where the platform forks) each worker boots once and runs
every window in a child forked from the booted state; the child copies the emulated LittleFS
first, so no schedule sees another's files. ``snapshot="scratch"`` builds and boots the robot
for every schedule instead; both give the same results, bit for bit (the same event hashes).
A replay file of a robot schedule stores the window's answers by point and replays from
scratch (version-1 files, absolute global indices, still replay by index).
"""

from __future__ import annotations

import atexit
import gc
import json
import os
import shutil
import tempfile
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from emu.choice import Point, PointLog, Strategy
from emu.detectors import (
    DETECTORS,
    Accept,
    DetectorSet,
    accepted,
    default_detectors,
    rank,
)
from emu.detectors.atomicity import Atomicity
from emu.errors import Finding
from emu.explore import (
    REPLAY_FORMAT,
    REPLAY_VERSION,
    ExploreResult,
    ReplayFile,
    ReplayVerdict,
    _import_root,
    _name,
    load_callable,
    make_strategy,
    minimize,
    program_spec,
    same_failure,
)
from emu.replay_file import ReplayFileError, check_log, read_replay_json
from emu.snapshot import DEFAULT_TIMEOUT_S, ChildFailed, ForkPool, fork_available, run_forked
from emu.strategies import DEFAULT_MAX_DELAY_US, Plan
from emu.strategies import Replay as ReplayStrategy

__all__ = [
    "KNOWN_FINDINGS", "KnownFinding", "Rebased", "RobotExploreResult", "RobotReplay",
    "RobotTarget", "WindowResult", "explore_robot", "known_accepts", "load_replay",
    "robot_detectors", "run_robot_schedule", "window_choice_points",
]

#: The robot's detectors: the standard set plus the atomicity detector (by switch name).
ROBOT_DETECTORS: dict[str, type] = {**{n: c for n, (c, _) in DETECTORS.items()},
                                    "atomicity": Atomicity}


# ---------------------------------------------------------------------- the target


@dataclass(frozen=True)
class RobotTarget:
    """The robot to explore: scenario, fix options, seed, the window, a check and a rig.

    ``scenario``: a TOML path (None: the built-in default). ``check(robot)`` returns False or
    raises AssertionError when the robot's state is wrong after the window. ``rig(robot)`` may
    change the built robot before it boots (e.g. add a task), as a test bench would.
    ``monitors``: factories of extra monitors, made when the window starts. ``profile``
    names the firmware build (services/profiles.py; None: the scenario's, then the default).
    """

    scenario: str | None = None
    fixes: tuple[str, ...] = ()
    seed: int | None = None
    after_ms: float = 4000.0
    window_ms: float = 500.0
    check: Callable[[Any], Any] | None = None
    rig: Callable[[Any], Any] | None = None
    monitors: tuple[Callable[[], Any], ...] = ()
    profile: str | None = None

    def __post_init__(self) -> None:
        if self.after_ms < 0:
            raise ValueError(f"after_ms must be >= 0, not {self.after_ms}")
        if self.window_ms <= 0:
            raise ValueError(f"window_ms must be > 0, not {self.window_ms}")
        from services.fixes import FirmwareFixes
        FirmwareFixes.of(self.fixes)  # names every unknown fix option
        if self.profile is not None:
            from services.profiles import profile_of
            profile_of(self.profile)  # names an unknown profile
        object.__setattr__(self, "fixes", tuple(self.fixes))

    @property
    def until_ms(self) -> float:
        return self.after_ms + self.window_ms

    def build(self, strategy: Strategy) -> Any:
        """The robot (not booted) with ``strategy`` answering from boot."""
        from robot.assembly import build_robot
        from services.fixes import FirmwareFixes
        kw: dict[str, Any] = {} if self.profile is None else {"profile": self.profile}
        robot = build_robot(self.load_scenario(), seed=self.seed,
                            fixes=FirmwareFixes.of(self.fixes), strategy=strategy, **kw)
        if self.rig is not None:
            self.rig(robot)
        return robot

    def load_scenario(self) -> Any:
        from world.scenario import default_scenario, load_scenario
        if self.scenario is None:
            return default_scenario()
        if not Path(self.scenario).is_file():
            raise ValueError(f"scenario file not found: {self.scenario}")
        return load_scenario(self.scenario)

    def describe(self) -> str:
        fixes = ", ".join(self.fixes) or "none"
        prof = f", profile {self.profile}" if self.profile else ""
        return (f"robot (scenario {self.scenario or 'default'}{prof}, fixes {fixes}, window "
                f"{self.after_ms:g}+{self.window_ms:g} ms)")

    # the same API as programs: emu.explore.explore(target, ...) comes here
    def explore(self, **kw: Any) -> RobotExploreResult:
        """:func:`explore_robot` of this target (what :func:`emu.explore.explore` calls)."""
        return explore_robot(self, **kw)

    def choice_points(self, *, max_delay_us: int = DEFAULT_MAX_DELAY_US) -> int:
        """Choice points of the nominal window."""
        return window_choice_points(self, max_delay_us=max_delay_us)

    def nominal_points(self, *, max_delay_us: int = DEFAULT_MAX_DELAY_US) -> Any:
        """The nominal window's points (:class:`emu.testing.NominalPoints`, for schedules())."""
        return window_nominal_points(self, max_delay_us=max_delay_us)

    def run_schedule(self, schedule: Any, **kw: Any) -> Any:
        """:func:`run_robot_schedule` of this target (what emu.testing.run_schedule calls)."""
        return run_robot_schedule(self, schedule, **kw)


class Rebased(Strategy):
    """``inner``'s answers with choice indices counted from ``base`` (the window's first)."""

    def __init__(self, inner: Strategy, base: int) -> None:
        self.inner = inner
        self.base = base
        self.max_delay_us = inner.max_delay_us

    def begin(self, kernel: Any) -> None:
        self.inner.begin(kernel)

    def choose(self, kind: str, n: int, task: Any, index: int) -> int:
        return self.inner.choose(kind, n, task, index - self.base)

    def __repr__(self) -> str:
        return f"Rebased({self.inner!r}, base={self.base})"


def _install(kernel: Any, strategy: Strategy) -> None:
    """Make ``strategy`` answer the paused kernel's choice points from now on."""
    kernel.strategy = strategy
    kernel._strategy = strategy  # the kernel reads its strategy from the slot
    kernel._sp_plain = False
    strategy.begin(kernel)


# ---------------------------------------------------------------------- known findings


@dataclass(frozen=True)
class KnownFinding:
    """A named known finding of the faithful firmware: its hazard, its fix and its rules."""

    name: str
    hazard: str
    fix: str | None
    rules: tuple[Accept, ...]
    what: str


#: What exploration of the faithful robot finds that the spec already names (accept these to
#: look for new findings). ``fix`` None: no fix option exists, accepted whatever the fixes.
KNOWN_FINDINGS: tuple[KnownFinding, ...] = (
    KnownFinding("H2", "H2", "h2", (Accept("deadline_overrun", "services/lidar_service.py:*"),),
                 "the ToF task overruns its period (it holds g_i2cMutex through its read)"),
    KnownFinding("H5", "H5", "h5", (Accept("race", "services/motion_service.py:*"),
                                    Accept("lockset", "services/motion_service.py:*")),
                 "the three command floats are loaded and stored without a lock"),
    KnownFinding("H1", "H1", "h1", (Accept("race", "*", "'AprilTagService.detector_'"),
                                    Accept("lockset", "*", "'AprilTagService.detector_'"),
                                    Accept("race", "*", "'CameraService.consumer_'"),
                                    Accept("lockset", "*", "'CameraService.consumer_'")),
                 "a same-mode consumer switch swaps and deactivates while cam runs onFrame"),
    KnownFinding("H7", "H7", "h7s", (Accept("race", "*", "'CameraService."),
                                     Accept("lockset", "*", "'CameraService."),
                                     Accept("race", "*", "'AprilTagService.detector_'"),
                                     Accept("lockset", "*", "'AprilTagService.detector_'")),
                 "camera control flags handed between async_tcp, loopTask and cam without a "
                 "lock or ordering"),
    KnownFinding("H8", "H8", "h8", (Accept("race", "*", "'WebWS.ws_."),
                                    Accept("lockset", "*", "'WebWS.ws_."),
                                    Accept("race", "*", "'WebWS.poll."),
                                    Accept("lockset", "*", "'WebWS.poll.")),
                 "WebWS's client list and cleanup timer used from several tasks without a lock"),
    KnownFinding("H15", "H15", "h15", (Accept("race", "*", "'WebWS.on"),
                                       Accept("lockset", "*", "'WebWS.on")),
                 "WebWS's callbacks assigned by loopTask while async_tcp may call them"),
    KnownFinding("H17", "H17", "h17", (Accept("race", "*", "'ActuatorService."),
                                       Accept("lockset", "*", "'ActuatorService.")),
                 "servo, buzzer and LED state set from loopTask, async_tcp and chime without a "
                 "lock"),
    KnownFinding("H12", "H12", "h12", (Accept("race", "services/drivers/bmi270_driver.py:*"),
                                       Accept("lockset", "services/drivers/bmi270_driver.py:*"),
                                       Accept("race", "services/odom_service.py:*",
                                              "'OdomService.imuReady_'"),
                                       Accept("lockset", "services/odom_service.py:*",
                                              "'OdomService.imuReady_'")),
                 "BMI270 driver state, and the imuReady_ flag that gates the caller-task hooks, "
                 "used from several tasks without a lock"),
    KnownFinding("H18", "H18", "h18", (Accept("race", "*", "'BoardPowerLib."),
                                       Accept("lockset", "*", "'BoardPowerLib.")),
                 "the rail flag switched by loopTask and the setters' tasks and read by motion "
                 "without a lock"),
    KnownFinding("H13", "H13", "h13", (Accept("atomicity", message="'PoseBus.pose'"),),
                 "PoseBus get -> modify -> update in two critical sections"),
)


def known_accepts(fixes: Iterable[str] = (), names: Iterable[str] | None = None
                  ) -> list[KnownFinding]:
    """The known findings to accept for a build with ``fixes`` on (those whose fix is off).

    ``names`` picks some by name ("H5"); None takes every one whose fix is off."""
    on = set(fixes)
    table = {k.name: k for k in KNOWN_FINDINGS}
    if names is None:
        return [k for k in KNOWN_FINDINGS if k.fix is None or k.fix not in on]
    out = []
    for n in names:
        if n not in table:
            raise ValueError(f"unknown known finding {n!r}; known: {', '.join(table)}, known")
        out.append(table[n])
    return out


def _accept_rules(accept: Iterable[Any], fixes: Sequence[str]
                  ) -> tuple[tuple[Accept, ...], dict[Accept, str]]:
    """Accept rules from Accept objects, KnownFindings, their names, or "known"; rule -> name."""
    rules: list[Accept] = []
    names: dict[Accept, str] = {}
    for a in accept:
        if isinstance(a, Accept):
            items: list[tuple[Accept, str]] = [(a, f"{a.kind}@{a.site}")]
        elif isinstance(a, KnownFinding):
            items = [(r, a.name) for r in a.rules]
        elif a == "known":
            items = [(r, k.name) for k in known_accepts(fixes) for r in k.rules]
        elif isinstance(a, str):
            items = [(r, k.name) for k in known_accepts(fixes, [a]) for r in k.rules]
        else:
            raise ValueError(f"cannot accept {a!r}: an Accept, a KnownFinding, its name or "
                             f"'known'")
        for r, n in items:
            if r not in names:
                rules.append(r)
                names[r] = n
    return tuple(rules), names


# ---------------------------------------------------------------------- detectors


class _CountingSet(DetectorSet):
    """A DetectorSet that counts each accepted finding under the name of its rule."""

    def __init__(self, *a: Any, names: dict[Accept, str] | None = None, **kw: Any) -> None:
        super().__init__(*a, **kw)
        self.rule_names = names or {}
        self.counts: dict[str, int] = {}

    def report(self, kind: str, message: str, *, severity: str = "error",
               tasks: Sequence[str] = (), sites: Sequence[str] = (), **data: Any) -> Any:
        for r in self.accept:
            if r.matches(kind, sites, message):
                n = self.rule_names.get(r, f"{r.kind}@{r.site}")
                self.counts[n] = self.counts.get(n, 0) + 1
                return None
        return super().report(kind, message, severity=severity, tasks=tasks, sites=sites,
                              **data)


def robot_detectors(*, disable: Iterable[str] = (), accept: Iterable[Accept] = (),
                    stop: str = "error") -> DetectorSet:
    """The robot's detector set: :func:`default_detectors` plus :class:`Atomicity`."""
    off = set(disable)
    std = default_detectors(disable=off - {"atomicity"}, accept=accept, stop=stop)
    dets = list(std.detectors)
    if "atomicity" not in off:
        dets.append(Atomicity())
    return DetectorSet(dets, accept=accept, stop=stop)


def _detectors_from_config(cfg: dict[str, Any], names: dict[Accept, str]) -> _CountingSet:
    dets = []
    for name, opts in cfg.get("detectors", {}).items():
        if name not in ROBOT_DETECTORS:
            raise ValueError(f"unknown detector {name!r}; known: {list(ROBOT_DETECTORS)}")
        dets.append(ROBOT_DETECTORS[name](**opts))
    rules = [Accept(**a) for a in cfg.get("accept", ())]
    return _CountingSet(dets, accept=rules, stop=cfg.get("stop", "error"), names=names)


def _detector_config(detectors: DetectorSet | str | None, rules: tuple[Accept, ...]
                     ) -> dict[str, Any] | None:
    if detectors is None:
        return None
    if detectors == "default":
        detectors = robot_detectors(accept=rules)
    elif isinstance(detectors, str):
        raise ValueError(f"detectors must be 'default', a DetectorSet or None, not {detectors!r}")
    cfg = detectors.config()
    have = {Accept(**a) for a in cfg.get("accept", ())}
    cfg["accept"] = cfg.get("accept", []) + [r.to_json() for r in rules if r not in have]
    return cfg


# ---------------------------------------------------------------------- one window


@dataclass
class WindowResult:
    """What one robot schedule showed (sent from a forked child, so plain data)."""

    finding: dict[str, Any] | None
    event_hash: str
    log: list[tuple[Point, int]]  # the window's non-nominal answers by point
    base: int
    window_choices: int
    warnings: list[dict[str, Any]] = field(default_factory=list)
    accepted: dict[str, int] = field(default_factory=dict)
    divergence: str | None = None
    end_ms: float = 0.0
    points: tuple[int, ...] | None = None  # "profile" jobs: the focus points, window-relative
    nominal: tuple[Point, ...] | None = None  # "profile" jobs: every point of the window
    focus: tuple[Point, ...] | None = None  # "profile" jobs: the focus points as points

    @property
    def failure(self) -> Finding | None:
        return Finding.from_json(self.finding) if self.finding is not None else None


@dataclass(frozen=True)
class WindowSpec:
    """Everything about a robot schedule except its strategy: target, detectors, criteria."""

    target: RobotTarget
    detectors: dict[str, Any] | None = None
    accept: tuple[Accept, ...] = ()
    names: tuple[tuple[Accept, str], ...] = ()
    fail_on: str = "error"
    max_delay_us: int = DEFAULT_MAX_DELAY_US
    strategy: Any = "pct"

    def strategy_of(self, job: tuple[Any, ...], addresser: Any, base: int
                    ) -> tuple[Strategy, Any]:
        """The strategy to install for ``job`` and the object whose ``log`` (answers by
        point) and ``diverged`` tell what it did; ``addresser`` continues the boot's counts,
        ``base`` is the window's first global index (index-based strategies are rebased).

        Jobs: ``("run", r, params)`` explore's run *r*; ``("plan", plan)`` a plan of
        ``(Point, answer)`` (a bare int: a window-relative index); ``("schedule", s)`` a drawn
        :class:`emu.testing.Schedule`; ``("replay", log)`` a saved log by point;
        ``("replay_index", log)`` a version-1 log with absolute indices; ``("profile",)`` the
        nominal window, noting its points and the focus strategy's (:mod:`emu.focus`)."""
        from emu.testing import Schedule
        kind = job[0]
        mx = self.max_delay_us
        if kind == "profile":
            log = PointLog(mx, addresser)
            return Rebased(log, base), log
        if kind == "run":
            rec = Plan((), under=Rebased(make_strategy(self.strategy, job[1], **job[2]), base),
                       addresser=addresser)
            return rec, rec
        if kind in ("plan", "schedule"):
            sched = job[1] if kind == "schedule" else Schedule(tuple(job[1]), max_delay_us=mx)
            plan = sched.strategy(addresser=addresser)
            return Rebased(plan, base), plan
        if kind == "replay":
            plan = Plan(job[1], max_delay_us=mx, strict=True, addresser=addresser)
            return plan, plan
        if kind == "replay_index":
            rep = ReplayStrategy(job[1], max_delay_us=mx)
            rec = Plan((), under=rep, addresser=addresser)
            rec.diverged_of = rep  # type: ignore[attr-defined]
            return rec, rec
        raise ValueError(f"unknown robot job {kind!r}")


class Booted:
    """A robot booted on the nominal schedule to the window's start (the snapshot)."""

    def __init__(self, spec: WindowSpec, monitors: Iterable[Any] = ()) -> None:
        self.spec = spec
        t = spec.target
        self.boot_plan = Plan((), max_delay_us=spec.max_delay_us)  # addresses the boot's points
        self.robot = t.build(self.boot_plan)
        for m in monitors:  # e.g. a recorder of the whole run (replay --trace)
            self.robot.kernel.attach(m)
        self.robot.run(until_ms=t.after_ms)
        self.base = self.robot.kernel.n_choices

    def window(self, job: tuple[Any, ...], *, private_fs: bool,
               monitors: Iterable[Any] = ()) -> WindowResult:
        """Run the window under ``job``'s strategy (this consumes the booted state)."""
        spec = self.spec
        robot = self.robot
        k = robot.kernel
        if private_fs:
            _private_littlefs(robot)
        strat, played = spec.strategy_of(job, self.boot_plan.addresser, self.base)
        _install(k, strat)
        dets = None
        if spec.detectors is not None:
            dets = _detectors_from_config(spec.detectors, dict(spec.names))
        mons = ([dets] if dets is not None else []) + [m() for m in spec.target.monitors]
        mons.extend(monitors)
        profile = None
        if job[0] == "profile":
            from emu.focus import InteractionProfile
            profile = InteractionProfile()
            mons.append(profile)
        for m in mons:
            k.attach(m)
            if hasattr(m, "on_start"):
                m.on_start(k)
        if not k.ended:
            robot.run(until_ms=spec.target.until_ms)
        divergence = None
        if job[0] in ("replay", "replay_index"):
            checked = getattr(played, "diverged_of", played)
            try:
                checked.verify()
            except Exception:  # noqa: BLE001 - divergence is reported, not raised
                pass
            divergence = checked.diverged
        f, kernel_accepted = self.verdict()
        counts = dict(dets.counts) if dets is not None else {}
        for n, c in kernel_accepted.items():
            counts[n] = counts.get(n, 0) + c
        warnings = [w.to_json() for w in k.findings if w.severity == "warning"]
        if private_fs and robot._temp is not None:
            shutil.rmtree(robot._temp, ignore_errors=True)  # the child's copy of the LittleFS
        points = nominal = focus = None
        if profile is not None:
            points = tuple(i - self.base for i in profile.points() if i >= self.base)
            nominal = tuple(played.points)
            at = dict(zip(played.indices, played.points, strict=True))  # window-relative
            points = tuple(i for i in points if i in at)
            focus = tuple(at[i] for i in points)
        log = [] if job[0] == "profile" else list(played.log)
        return WindowResult(f.to_json() if f is not None else None, k.event_hash(),
                            log, self.base, k.n_choices - self.base, warnings, counts,
                            divergence, k.now_ns / 1e6, points, nominal, focus)

    def verdict(self) -> tuple[Finding | None, dict[str, int]]:
        """The first finding at ``fail_on`` or worse not accepted, else a failed check."""
        spec = self.spec
        k = self.robot.kernel
        floor = rank(spec.fail_on)
        names = dict(spec.names)
        counts: dict[str, int] = {}
        for f in k.findings:
            if rank(f.severity) >= floor or f.severity == "failure":
                if not accepted(f, spec.accept):
                    return f, counts
                for r in spec.accept:
                    if r.matches(f.kind, f.sites, f.message):
                        n = names.get(r, f"{r.kind}@{r.site}")
                        counts[n] = counts.get(n, 0) + 1
                        break
        check = spec.target.check
        if check is None:
            return None, counts
        try:
            ok = check(self.robot)
        except AssertionError as e:
            return Finding("check", f"{_name(check)}() failed: {e}" if str(e) else
                           f"{_name(check)}() failed", time_ns=k.now_ns,
                           severity="failure"), counts
        if ok is False:
            return Finding("check", f"{_name(check)}() returned False", time_ns=k.now_ns,
                           severity="failure"), counts
        return None, counts

    def close(self) -> None:
        self.robot.close()


def _littlefs_of(robot: Any) -> Any:
    """The firmware's LittleFS object (set up by make_app; found in its closure before boot)."""
    from services.config.littlefs import LittleFS
    fw = getattr(robot.app, "firmware", None)
    if fw is not None and isinstance(getattr(fw, "fs", None), LittleFS):
        return fw.fs
    seen: set[int] = set()
    todo: list[Any] = [robot.app]
    while todo:
        fn = todo.pop()
        if id(fn) in seen:
            continue
        seen.add(id(fn))
        for cell in getattr(fn, "__closure__", None) or ():
            try:
                v = cell.cell_contents
            except ValueError:
                continue
            if isinstance(v, LittleFS):
                return v
            if callable(v):
                todo.append(v)
    return None


def _private_littlefs(robot: Any) -> None:
    """Give a forked child its own copy of the robot's LittleFS directory."""
    fs = _littlefs_of(robot)
    src = Path(robot.fs_root)
    dst = Path(tempfile.mkdtemp(prefix="bugbot-littlefs-fork-"))
    if src.is_dir():
        shutil.copytree(src, dst, dirs_exist_ok=True)
    robot.fs_root = dst
    robot._temp = str(dst)
    if fs is not None:
        fs.root = dst


def run_scratch(spec: WindowSpec, job: tuple[Any, ...], monitors: Iterable[Any] = ()
                ) -> WindowResult:
    """One schedule from scratch in this process: build, boot to the window, run it."""
    b = Booted(spec)
    try:
        return b.window(job, private_fs=False, monitors=monitors)
    finally:
        b.close()


# ---------------------------------------------------------------------- runners


def _child_result(value: Any, job: tuple[Any, ...]) -> WindowResult:
    if isinstance(value, WindowResult):
        return value
    reason = str(value) if isinstance(value, ChildFailed) else repr(value)
    f = Finding("child_crash", f"the schedule {job[0]} {job[1]!r} did not complete in its "
                f"forked child: {reason}", severity="failure")
    return WindowResult(f.to_json(), "", [], 0, 0)


class LocalRunner:
    """Runs robot schedules in this process: forked from one booted robot, or from scratch."""

    def __init__(self, spec: WindowSpec, mode: str = "fork",
                 timeout_s: float | None = DEFAULT_TIMEOUT_S) -> None:
        if mode not in ("fork", "scratch"):
            raise ValueError(f"snapshot mode must be 'fork' or 'scratch', not {mode!r}")
        self.spec = spec
        self.mode = mode
        self.timeout_s = timeout_s
        self.booted: Booted | None = None
        self.boots = 0

    def run(self, job: tuple[Any, ...]) -> WindowResult:
        """One schedule's result (a child that fails is reported as a "child_crash" finding)."""
        if self.mode == "scratch":
            self.boots += 1
            return run_scratch(self.spec, job)
        if self.booted is None:
            self.booted = Booted(self.spec)
            self.boots += 1
            gc.collect()
            gc.freeze()  # the children then leave the booted heap's pages shared
        b = self.booted
        return _child_result(run_forked(lambda: b.window(job, private_fs=True),
                                        timeout_s=self.timeout_s), job)

    def map(self, jobs: Iterable[tuple[int, tuple[Any, ...]]],
            stop: Callable[[], bool] = lambda: False) -> Iterator[tuple[int, WindowResult]]:
        for job_id, job in jobs:
            if stop():
                return
            yield job_id, self.run(job)

    def close(self) -> None:
        if self.booted is not None:
            self.booted.close()
            self.booted = None
            gc.unfreeze()


def _serve(runner: LocalRunner, job: tuple[Any, ...]) -> WindowResult:
    return runner.run(job)


class PoolRunner:
    """Runs robot schedules in ``jobs`` worker processes, each with its own :class:`LocalRunner`
    (so each boots once and forks per schedule)."""

    def __init__(self, spec: WindowSpec, jobs: int, mode: str = "fork",
                 timeout_s: float | None = DEFAULT_TIMEOUT_S) -> None:
        self.spec = spec
        self.mode = mode
        self.pool = ForkPool(jobs, lambda: LocalRunner(spec, mode, timeout_s), _serve)

    def run(self, job: tuple[Any, ...]) -> WindowResult:
        out = None
        for _, res in self.map([(0, job)]):
            out = res
        assert out is not None
        return out

    def map(self, jobs: Iterable[tuple[int, tuple[Any, ...]]],
            stop: Callable[[], bool] = lambda: False) -> Iterator[tuple[int, WindowResult]]:
        jl = {}

        def feed() -> Iterator[tuple[int, tuple[Any, ...]]]:
            for job_id, job in jobs:
                jl[job_id] = job
                yield job_id, job
        for job_id, value in self.pool.map_until(feed(), stop):
            yield job_id, _child_result(value, jl.pop(job_id))

    def close(self) -> None:
        self.pool.close()


def resolve_mode(snapshot: str) -> str:
    """"auto" -> "fork" where this platform forks, else "scratch"; checks the name."""
    if snapshot not in ("auto", "fork", "scratch"):
        raise ValueError(f"snapshot must be 'auto', 'fork' or 'scratch', not {snapshot!r}")
    if snapshot == "auto":
        return "fork" if fork_available() else "scratch"
    if snapshot == "fork" and not fork_available():
        return "scratch"  # the fallback: same results, from scratch
    return snapshot


def make_runner(spec: WindowSpec, jobs: int = 1, snapshot: str = "auto",
                timeout_s: float | None = DEFAULT_TIMEOUT_S) -> LocalRunner | PoolRunner:
    """A runner for ``spec``: ``jobs`` workers where fork is available, else one, in process."""
    mode = resolve_mode(snapshot)
    if jobs < 1:
        raise ValueError(f"jobs must be >= 1, not {jobs}")
    if jobs > 1 and fork_available():
        return PoolRunner(spec, jobs, mode, timeout_s)
    return LocalRunner(spec, mode, timeout_s)


# ---------------------------------------------------------------------- exploration


@dataclass
class RobotExploreResult(ExploreResult):
    """:class:`ExploreResult` of a robot exploration, with what was accepted and how it ran."""

    target: RobotTarget | None = None
    accepted: dict[str, int] = field(default_factory=dict)
    snapshot: str = "fork"
    jobs: int = 1
    window_choices: int = 0
    hashes: list[str] = field(default_factory=list)
    first_s: float = 0.0  # wall seconds to the nominal window's result (the boot included)

    @property
    def steady_per_s(self) -> float:
        """Schedules per second after the nominal window (the workers booted by then)."""
        dt = self.elapsed_s - self.first_s
        return (self.runs - 1) / dt if self.runs > 1 and dt > 0 else 0.0

    def __str__(self) -> str:
        where = self.target.describe() if self.target is not None else "robot"
        head = f"{where}; snapshot {self.snapshot}, {self.jobs} worker(s)"
        if not self.failed:
            body = (f"explore: no failure in {self.runs} robot schedules "
                    f"({self.runs_per_s:.1f} schedules/s, {self.window_choices} choice points "
                    f"in the nominal window)")
        elif self.replay is None:
            body = f"explore: FAILED after {self.runs} schedules\n{self.finding}"
        else:
            plan = ", ".join(f"{p}={a}" for p, a in self.replay.log) or "nominal"
            body = (f"explore: FAILED after {self.runs} schedules\n{self.finding}\nminimal "
                    f"schedule ({len(self.replay.log)} of {self.original_choices} answers): "
                    f"{plan}")
        acc = "; ".join(f"{n} x{c}" for n, c in sorted(self.accepted.items()))
        return f"{head}\n{body}" + (f"\naccepted: {acc}" if acc else "\naccepted: nothing")


def explore_robot(target: RobotTarget, *, runs: int = 100,
                  strategy: str | Callable[[int], Strategy] = "pct", depth: int = 2,
                  seed: int = 0, detectors: DetectorSet | str | None = "default",
                  accept: Iterable[Any] = (), fail_on: str = "error",
                  max_delay_us: int = DEFAULT_MAX_DELAY_US, minimize_failure: bool = True,
                  jobs: int = 1, snapshot: str = "auto",
                  progress: Callable[[int, int], None] | None = None,
                  timeout_s: float | None = DEFAULT_TIMEOUT_S, keep_hashes: bool = False,
                  cluster: str | None = None, **ignored: Any) -> RobotExploreResult:
    """Run up to ``runs`` robot schedules; stop at the first failure and minimize it.

    Run 0 is the nominal window; run *r* uses ``make_strategy(strategy, r)`` over the window's
    choice points. ``accept``: Accept rules, :class:`KnownFinding` s, their names ("H5") or
    "known" (every known finding whose fix is off); the result counts what each accepted.
    ``jobs`` workers, each booting once (``snapshot="fork"``) or every schedule ("scratch").
    The result is the same whatever ``jobs`` and ``snapshot``. ``cluster``: a Ray address
    ("auto", "local", "ray://host:10001"): ``jobs`` Ray actors instead of local workers
    (:mod:`robot.cluster`; needs the optional ``ray`` package).
    """
    unknown = set(ignored) - {"until_ms", "check", "program", "kernel_seed"}
    if unknown:
        raise TypeError(f"explore() of a robot got unexpected arguments {sorted(unknown)}")
    if ignored.get("check") is not None:
        raise ValueError("a robot target takes its check as RobotTarget(check=...)")
    if runs < 1:
        raise ValueError(f"runs must be >= 1, not {runs}")
    t0 = time.perf_counter()
    rules, names = _accept_rules(accept, target.fixes)
    cfg = _detector_config(detectors, rules)
    spec = WindowSpec(target, cfg, rules, tuple(names.items()), fail_on, max_delay_us,
                      strategy)
    mode = resolve_mode(snapshot)
    runner: Any
    if cluster is not None:
        from robot.cluster import RayRunner
        runner = RayRunner(spec, jobs, cluster, mode, timeout_s)
        n_workers = jobs
    else:
        runner = make_runner(spec, jobs, mode, timeout_s)
        n_workers = jobs if isinstance(runner, PoolRunner) else 1
    counts: dict[str, int] = {}
    warnings: dict[tuple[str, tuple[str, ...]], Finding] = {}
    hashes: list[str] = []

    def note(res: WindowResult) -> None:
        for n, c in res.accepted.items():
            counts[n] = counts.get(n, 0) + c
        for w in res.warnings:
            f = Finding.from_json(w)
            warnings.setdefault((f.kind, f.sites), f)

    try:
        # run 0: the nominal window (measuring the focus points when the strategy needs them)
        first = runner.run(("profile",) if strategy == "focus" else ("plan", ()))
        first_s = time.perf_counter() - t0
        note(first)
        hashes.append(first.event_hash)
        k_points = max(1, first.window_choices)
        params: dict[str, Any] = {"seed": seed, "depth": depth, "k": k_points,
                                  "max_delay_us": max_delay_us}
        if strategy == "focus":
            params["points"] = first.points
        done = 1
        fail_run: int | None = 0 if first.finding is not None else None
        if progress:
            progress(done, runs)
        results: dict[int, WindowResult] = {0: first}
        if fail_run is None and runs > 1:
            failing: list[int] = []
            jobs_iter = ((r, ("run", r, params)) for r in range(1, runs))
            for r, res in runner.map(jobs_iter, stop=lambda: bool(failing)):
                results[r] = res
                done += 1
                if res.finding is not None:
                    failing.append(r)
                if progress and (done % 10 == 0 or res.finding is not None):
                    progress(done, runs)
            # the earliest failure decides (every earlier schedule ran: jobs go out in order)
            if failing:
                fail_run = min(failing)
            # count only the schedules up to the decisive one, whatever the worker count
            last = fail_run if fail_run is not None else runs - 1
            for r in range(1, last + 1):
                note(results[r])
                if keep_hashes:
                    hashes.append(results[r].event_hash)
            done = last + 1
        n_choices = first.window_choices
        if fail_run is None:
            return RobotExploreResult(False, None, done, None, None,
                                      elapsed_s=time.perf_counter() - t0,
                                      choice_points=k_points, warnings=list(warnings.values()),
                                      target=target, accepted=counts, snapshot=mode,
                                      jobs=n_workers, window_choices=n_choices, hashes=hashes,
                                      first_s=first_s)
        res = results[fail_run]
        finding = res.failure
        assert finding is not None
        original = list(res.log)
        n_min = 0
        if finding.kind != "child_crash" and minimize_failure and original:
            res, finding, n_min = _minimized(runner, spec, res, finding)
        replay = None
        if finding is not None and finding.kind != "child_crash":
            replay = RobotReplay.of(spec, res, finding, strategy, fail_run + 1)
        return RobotExploreResult(True, finding, fail_run + 1, replay, None, len(original),
                                  n_min, time.perf_counter() - t0, k_points,
                                  list(warnings.values()), target=target, accepted=counts,
                                  snapshot=mode, jobs=n_workers, window_choices=n_choices,
                                  hashes=hashes, first_s=first_s)
    finally:
        runner.close()


def _minimized(runner: Any, spec: WindowSpec, res: WindowResult, finding: Finding, *,
               max_runs: int = 2000) -> tuple[WindowResult, Finding, int]:
    """``res``'s answers delta-debugged to a 1-minimal plan of points (run by ``runner``)."""

    class _Spec:  # what minimize() needs: run(strategy) -> (kernel, finding)
        max_delay_us = spec.max_delay_us

        @staticmethod
        def run(strat: Any) -> tuple[None, Finding | None]:
            return None, runner.run(("plan", list(strat.plan.items()))).failure

    plan, n_min = minimize(_Spec(), res.log, finding,  # type: ignore[arg-type]
                           max_runs=max_runs)
    res2 = runner.run(("plan", plan))
    if same_failure(finding, res2.failure):
        assert res2.failure is not None
        return res2, res2.failure, n_min
    return res, finding, n_min


_RUNNERS: dict[Any, LocalRunner] = {}


def shared_runner(spec: WindowSpec) -> LocalRunner:
    """A runner kept for this process (one boot per spec: Hypothesis examples share it)."""
    key = (spec.target, json.dumps(spec.detectors, sort_keys=True), spec.accept, spec.fail_on,
           spec.max_delay_us)
    r = _RUNNERS.get(key)
    if r is None:
        if not _RUNNERS:
            atexit.register(_close_runners)
        r = _RUNNERS[key] = LocalRunner(spec, resolve_mode("auto"))
    return r


def _close_runners() -> None:
    for r in _RUNNERS.values():
        r.close()
    _RUNNERS.clear()


def run_robot_schedule(target: RobotTarget, schedule: Any, *,
                       detectors: DetectorSet | str | None = "default", accept: Iterable[Any] = (),
                       fail_on: str = "error", replay_dir: str | None = None,
                       name: str | None = None, minimize: bool = True) -> WindowResult:
    """Run one drawn schedule in ``target``'s window; raise ScheduleFailure if it fails.

    The window is forked from a boot kept for this process (one per target and settings). A
    failing schedule of a seeded strategy or of two or more answers is first reduced to a
    1-minimal plan of points (``minimize``; at most 100 more windows). On failure the replay is
    saved as ``<replay_dir>/<test name>.json`` (as for programs)."""
    from emu.testing import (
        Schedule,
        ScheduleFailure,
        _default_replay_dir,
        _test_name,
        searching,
    )
    rules, names = _accept_rules(accept, target.fixes)
    spec = WindowSpec(target, _detector_config(detectors, rules), rules, tuple(names.items()),
                      fail_on, schedule.max_delay_us)
    runner = shared_runner(spec)
    drawn = schedule
    for schedule in drawn.runs():
        res = runner.run(("schedule", schedule))
        if res.failure is not None:
            break
    else:
        return res
    f = res.failure
    assert f is not None
    if searching():  # Hypothesis's search or shrink: its final run minimizes and saves
        raise ScheduleFailure(f, schedule, None, None, drawn)
    if minimize and f.kind != "child_crash" and (schedule.seed is not None or len(res.log) > 1
                                                 or any(isinstance(p, int)
                                                        for p, _ in schedule.plan)):
        res, f, _ = _minimized(runner, spec, res, f, max_runs=100)
        schedule = Schedule(tuple(res.log), max_delay_us=schedule.max_delay_us)
    path = None
    if replay_dir != "" and f.kind != "child_crash":
        rep = RobotReplay.of(spec, res, f, "hypothesis", 1)
        path = rep.save(os.path.join(replay_dir or _default_replay_dir(),
                                     (name or _test_name(target.run_schedule)) + ".json"))
    raise ScheduleFailure(f, schedule, path, None, drawn)


def window_choice_points(target: RobotTarget, *, max_delay_us: int = DEFAULT_MAX_DELAY_US
                         ) -> int:
    """How many choice points the nominal window of ``target`` has."""
    return max(1, len(window_nominal_points(target, max_delay_us=max_delay_us).points))


_NOMINAL: dict[Any, Any] = {}


def window_nominal_points(target: RobotTarget, *, max_delay_us: int = DEFAULT_MAX_DELAY_US
                          ) -> Any:
    """The nominal window's points and focus points (:class:`emu.testing.NominalPoints`,
    measured once per process)."""
    from emu.testing import NominalPoints
    key = (target, max_delay_us)
    got = _NOMINAL.get(key)
    if got is None:
        spec = WindowSpec(target, None, max_delay_us=max_delay_us)
        res = shared_runner(spec).run(("profile",))
        if res.nominal is None:
            raise RuntimeError(f"the nominal window of {target.describe()} did not complete: "
                               f"{res.finding}")
        got = _NOMINAL[key] = NominalPoints(res.nominal, res.focus or (), res.points or ())
    return got


# ---------------------------------------------------------------------- replay files


@dataclass
class RobotReplay(ReplayFile):
    """A saved robot schedule: the target, settings, the window's answers by point (a version-1
    file's ``index_log``: absolute global indices), what it showed."""

    log: list[tuple[Point, int]]
    scenario: str | None = None
    fixes: list[str] = field(default_factory=list)
    robot_seed: int | None = None
    after_ms: float = 4000.0
    window_ms: float = 500.0
    rig: str | None = None
    check: str | None = None
    profile: str | None = None
    root: str | None = None
    max_delay_us: int = DEFAULT_MAX_DELAY_US
    detectors: dict[str, Any] | None = None
    fail_on: str = "error"
    accept: list[dict[str, str]] = field(default_factory=list)
    accept_names: dict[str, str] = field(default_factory=dict)
    finding: dict[str, Any] | None = None
    event_hash: str | None = None
    runs: int | None = None
    strategy: str | None = None
    index_log: list[tuple[int, str, int]] | None = None

    @classmethod
    def of(cls, spec: WindowSpec, res: WindowResult, f: Finding | None, strategy: Any,
           runs: int) -> RobotReplay:
        """The replay of ``res`` (a schedule run under ``spec``) showing ``f`` (or nothing)."""
        t = spec.target
        for fn, what in ((t.rig, "rig"), (t.check, "check")):
            if fn is not None and program_spec(fn) is None:
                raise ValueError(f"the robot's {what} {fn!r} is not a module-level function, "
                                 f"so a replay file cannot name it")
        root = _import_root(t.check or t.rig) if (t.check or t.rig) else None
        return cls(log=list(res.log), scenario=t.scenario, fixes=list(t.fixes),
                   robot_seed=t.seed, after_ms=t.after_ms, window_ms=t.window_ms,
                   rig=program_spec(t.rig) if t.rig else None,
                   check=program_spec(t.check) if t.check else None, profile=t.profile,
                   root=root,
                   max_delay_us=spec.max_delay_us, detectors=spec.detectors,
                   fail_on=spec.fail_on, accept=[a.to_json() for a in spec.accept],
                   accept_names={json.dumps(a.to_json(), sort_keys=True): n
                                 for a, n in spec.names},
                   finding=f.to_json() if f is not None else None,
                   event_hash=res.event_hash, runs=runs,
                   strategy=strategy if isinstance(strategy, str) else _name(strategy))

    # ---------------------------------------------------------------- files

    def to_json(self) -> dict[str, Any]:
        if self.index_log is not None:
            version, log = 1, [list(e) for e in self.index_log]
        else:
            version, log = REPLAY_VERSION, [[p.actor, p.kind, p.n, a] for p, a in self.log]
        return {
            "format": REPLAY_FORMAT, "version": version, "target": "robot",
            "program": "robot",
            "robot": {"scenario": self.scenario, "fixes": list(self.fixes),
                      "seed": self.robot_seed, "after_ms": self.after_ms,
                      "window_ms": self.window_ms, "rig": self.rig, "check": self.check,
                      "profile": self.profile},
            "root": self.root, "max_delay_us": self.max_delay_us, "detectors": self.detectors,
            "fail_on": self.fail_on, "accept": self.accept, "accept_names": self.accept_names,
            "finding": self.finding, "event_hash": self.event_hash, "runs": self.runs,
            "strategy": self.strategy, "log": log,
        }

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> RobotReplay:
        if d.get("format") != REPLAY_FORMAT or d.get("target") != "robot":
            raise ValueError("not a bugbot robot replay file (format or target field missing)")
        v = d.get("version")
        if not isinstance(v, int) or isinstance(v, bool) or not 1 <= v <= REPLAY_VERSION:
            raise ValueError(f"replay file version {v!r}; this emulator reads versions "
                             f"1..{REPLAY_VERSION}")
        r = d.get("robot")
        if not isinstance(r, dict):
            raise ValueError("robot replay file: the 'robot' field must be an object")
        try:
            check_log(d.get("log"), v)
        except ReplayFileError as e:
            raise ValueError(f"robot replay file: {e}") from e
        log: list[tuple[Point, int]] = []
        index_log = None
        if v == 1:
            index_log = [(int(i), str(kd), int(a)) for i, kd, a in d["log"]]
        else:
            log = [(Point(e[0], e[1], e[2]), e[3]) for e in d["log"]]
        return cls(log=log, index_log=index_log, scenario=r.get("scenario"),
                   fixes=list(r.get("fixes", [])),
                   robot_seed=r.get("seed"), after_ms=float(r.get("after_ms", 4000.0)),
                   window_ms=float(r.get("window_ms", 500.0)), rig=r.get("rig"),
                   check=r.get("check"), profile=r.get("profile"), root=d.get("root"),
                   max_delay_us=int(d.get("max_delay_us", DEFAULT_MAX_DELAY_US)),
                   detectors=d.get("detectors"), fail_on=d.get("fail_on", "error"),
                   accept=list(d.get("accept", [])),
                   accept_names=dict(d.get("accept_names", {})), finding=d.get("finding"),
                   event_hash=d.get("event_hash"), runs=d.get("runs"),
                   strategy=d.get("strategy"))

    # ---------------------------------------------------------------- running

    def target(self, base_dir: str | None = None) -> RobotTarget:
        """The :class:`RobotTarget` this replay runs (loading its rig and check)."""
        scenario = self.scenario
        if scenario is not None and not os.path.isabs(scenario) and base_dir and \
                not os.path.exists(scenario):
            alt = os.path.join(base_dir, scenario)
            if os.path.exists(alt):
                scenario = alt
        rig = load_callable(self.rig, self.root) if self.rig else None
        check = load_callable(self.check, self.root) if self.check else None
        return RobotTarget(scenario, tuple(self.fixes), self.robot_seed, self.after_ms,
                           self.window_ms, check, rig, profile=self.profile)

    def spec(self, base_dir: str | None = None) -> WindowSpec:
        accept = tuple(Accept(**a) for a in self.accept)
        names = tuple((a, self.accept_names.get(json.dumps(a.to_json(), sort_keys=True),
                                                f"{a.kind}@{a.site}")) for a in accept)
        return WindowSpec(self.target(base_dir), self.detectors, accept, names, self.fail_on,
                          self.max_delay_us, self.strategy or "pct")

    def run(self, *, monitors: Iterable[Any] = (), base_dir: str | None = None
            ) -> RobotReplayRun:
        """Replay from scratch in this process (``monitors`` watch the window, e.g. a trace)."""
        job = ("replay", self.log) if self.index_log is None else ("replay_index", self.index_log)
        res = run_scratch(self.spec(base_dir), job, monitors)
        f = res.failure
        exp = self.expected
        reproduced = (same_failure(exp, f) if exp is not None else f is None) and \
            res.divergence is None
        return RobotReplayRun(res, f, reproduced, res.event_hash == self.event_hash,
                              res.divergence)

    def upgraded(self, *, base_dir: str | None = None) -> RobotReplay:
        """This replay in the current version (answers by point), by replaying it once.

        ValueError unless the run reproduces the saved failure with the saved event hash."""
        if self.index_log is None:
            return self
        r = self.run(base_dir=base_dir)
        if not r.ok:
            raise ValueError(f"cannot upgrade a replay that does not reproduce: {r}")
        return replace(self, log=list(r.result.log), index_log=None)


@dataclass
class RobotReplayRun(ReplayVerdict):
    """A replayed robot schedule: what it showed and whether that is the saved run."""

    result: WindowResult
    finding: Finding | None
    reproduced: bool
    same_hash: bool
    divergence: str | None

    def run_hash(self) -> str:
        return self.result.event_hash


def load_replay(path: str | os.PathLike[str]) -> Any:
    """A replay file as :class:`RobotReplay` (target "robot") or :class:`emu.explore.Replay`."""
    from emu.explore import Replay
    d = read_replay_json(path)  # size, UTF-8 and JSON errors name the file's fault
    if isinstance(d, dict) and d.get("target") == "robot":
        return RobotReplay.from_json(d)
    return Replay.from_json(d)
