"""Schedule exploration: run a program under many schedules, minimize a failure, replay it.

::

    from emu.explore import explore
    res = explore(app_main, runs=2000, strategy="pct", depth=2, until_ms=50, check=counter_ok)
    if res.failed:
        print(res.finding)            # what went wrong, with tasks and call sites
        res.replay.save("lost.json")  # a versioned JSON file; Replay.load(...).run() repeats it

Run 0 is the nominal schedule; run *r* uses ``PCT(seed, r)`` (or ``Random``, or your factory).
A run fails on a finding of severity ``fail_on`` or worse (kernel crashes and misuse always),
or when ``check(kernel)`` returns False or raises AssertionError. The failing schedule is then
run again with each choice addressed by its stable :class:`emu.choice.Point` (task, kind, the
task's own n-th such choice), and minimized by delta debugging over those answers, each kept
hold then shortened: the result is 1-minimal (dropping any one answer makes the run pass).
Replay files (version 2) hold the answers by point; version-1 files (global indices) still
replay, by their indices, and :meth:`Replay.upgraded` converts one.
"""

from __future__ import annotations

import importlib
import inspect
import json
import os
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field, replace
from typing import Any, Self

from emu.choice import Point, Strategy, point_of
from emu.detectors import Accept, DetectorSet, accepted, default_detectors, from_config, rank
from emu.errors import Finding
from emu.focus import InteractionProfile
from emu.kernel import Kernel
from emu.replay_file import check_replay, read_replay_json
from emu.strategies import DEFAULT_MAX_DELAY_US, PCT, Perturb, Plan, Random
from emu.strategies import Replay as ReplayStrategy

__all__ = [
    "REPLAY_FORMAT", "REPLAY_VERSION", "ExploreResult", "Replay", "ReplayRun", "RunSpec",
    "explore", "minimize", "program_spec",
]

REPLAY_FORMAT = "bugbot-replay"
#: 2: the log names choice points by :class:`emu.choice.Point`, ``[actor, kind, n, answer]``;
#: 1: by global index, ``[index, kind, answer]`` (still read and replayed by index).
REPLAY_VERSION = 2

Check = Callable[[Kernel], Any]


# ---------------------------------------------------------------------- one run


@dataclass
class RunSpec:
    """Everything about a run except its schedule: program, horizon, detectors, pass criteria."""

    app_main: Callable[[], Any]
    until_ms: float | None = 1000.0
    seed: int = 0
    detectors: DetectorSet | None = None
    check: Check | None = None
    fail_on: str = "error"
    accept: tuple[Accept, ...] = ()
    max_delay_us: int = DEFAULT_MAX_DELAY_US

    def run(self, strategy: Strategy,
            monitors: Iterable[Any] = ()) -> tuple[Kernel, Finding | None]:
        """Run once under ``strategy``; the kernel and the failure it shows (or None)."""
        mons = [self.detectors] if self.detectors is not None else []
        mons.extend(monitors)
        k = Kernel(seed=self.seed, strategy=strategy, monitors=mons)
        k.run(self.app_main, until_ms=self.until_ms)
        return k, self.verdict(k)

    def verdict(self, k: Kernel) -> Finding | None:
        """The first finding at ``fail_on`` severity or worse not accepted, else a failed check."""
        floor = rank(self.fail_on)
        for f in k.findings:
            if (rank(f.severity) >= floor or f.severity == "failure") and \
                    not accepted(f, self.accept):
                return f
        if self.check is None:
            return None
        try:
            ok = self.check(k)
        except AssertionError as e:
            return Finding("check", f"{_name(self.check)}() failed: {e}" if str(e) else
                           f"{_name(self.check)}() failed", time_ns=k.now_ns,
                           severity="failure")
        if ok is False:
            return Finding("check", f"{_name(self.check)}() returned False",
                           time_ns=k.now_ns, severity="failure")
        return None


def _name(fn: Any) -> str:
    return getattr(fn, "__qualname__", None) or repr(fn)


def same_failure(a: Finding, b: Finding | None) -> bool:
    """Whether ``b`` is the failure ``a`` (same kind and, where it has them, the same sites)."""
    if b is None or b.kind != a.kind:
        return False
    return not a.sites or set(a.sites) == set(b.sites)


# ---------------------------------------------------------------------- replay files


def program_spec(fn: Any) -> str | None:
    """A ``module:function`` (or ``file.py:function``) spec naming ``fn``, if it has one."""
    mod = getattr(fn, "__module__", None)
    qn = getattr(fn, "__qualname__", "")
    if not mod or not qn or "<" in qn or "." in qn:
        return None
    if mod == "__main__" or mod.startswith("_bugbot_prog_"):
        try:
            return f"{os.path.abspath(inspect.getsourcefile(fn) or '')}:{qn}"
        except TypeError:
            return None
    return f"{mod}:{qn}"


def _import_root(fn: Any) -> str | None:
    """The sys.path entry from which ``fn``'s module imports (for a fresh process)."""
    mod = sys.modules.get(getattr(fn, "__module__", "") or "")
    path = getattr(mod, "__file__", None)
    if not path:
        return None
    root = os.path.dirname(os.path.abspath(path))
    name = mod.__name__
    if os.path.basename(path) == "__init__.py":
        root = os.path.dirname(root)
    for _ in range(name.count(".")):
        root = os.path.dirname(root)
    return root


def load_callable(spec: str, root: str | None = None) -> Callable[..., Any]:
    """Load ``module:function`` or ``path.py:function`` (adding ``root`` to sys.path if needed)."""
    from emu.program import load_program
    if root and root not in sys.path:
        sys.path.insert(0, root)
    importlib.invalidate_caches()
    return load_program(spec)


class ReplayVerdict:
    """What a replay showed against the saved run, and the verdict ``replay`` prints."""

    finding: Finding | None
    reproduced: bool
    same_hash: bool
    divergence: str | None

    def run_hash(self) -> str:
        """The replayed run's event hash."""
        raise NotImplementedError

    @property
    def ok(self) -> bool:
        """Reproduced with the saved event hash: a different hash is a different run."""
        return self.reproduced and self.same_hash

    def __str__(self) -> str:
        what = str(self.finding) if self.finding else "no failure"
        verdict = "reproduced exactly" if self.ok else (
            "NOT reproduced: same failure, different event hash" if self.reproduced
            else "NOT reproduced")
        extra = f"; diverged: {self.divergence}" if self.divergence else ""
        return f"{what}\n{verdict} (hash {self.run_hash()}){extra}"


@dataclass
class ReplayRun(ReplayVerdict):
    """A replayed run: its kernel, the failure it showed, and whether that is the saved one."""

    kernel: Kernel
    finding: Finding | None
    reproduced: bool
    same_hash: bool
    divergence: str | None
    log: list[tuple[Point, int]] = field(default_factory=list)

    def run_hash(self) -> str:
        return self.kernel.event_hash()


def write_replay_json(path: str | os.PathLike[str], data: dict[str, Any]) -> str:
    """Write a replay file (making its folder); returns the path."""
    p = os.fspath(path)
    d = os.path.dirname(p)
    if d:
        os.makedirs(d, exist_ok=True)
    with open(p, "w") as f:
        json.dump(data, f, indent=1)
        f.write("\n")
    return p


class ReplayFile:
    """What every replay file class shares: saving and loading its JSON, and its saved
    failure as a Finding (the class has ``to_json``, ``from_json`` and ``finding``)."""

    finding: dict[str, Any] | None

    def save(self, path: str | os.PathLike[str]) -> str:
        """Write the replay as JSON; returns the path."""
        return write_replay_json(path, self.to_json())  # type: ignore[attr-defined]

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Self:
        """Read and validate a replay file (OSError, or ReplayFileError naming the field)."""
        return cls.from_json(read_replay_json(path))  # type: ignore[attr-defined,no-any-return]

    @property
    def expected(self) -> Finding | None:
        """The saved failure as a Finding (kind, message, sites, tasks)."""
        return Finding.from_json(self.finding) if self.finding is not None else None


@dataclass
class Replay(ReplayFile):
    """A saved schedule: program, settings and the non-nominal answers, with what it showed.

    ``log`` holds the answers by stable point ``(Point, answer)``; a version-1 file's
    ``index_log`` ``(index, kind, answer)`` is replayed by global index instead (and saved
    as version 1 again, unless :meth:`upgraded`)."""

    log: list[tuple[Point, int]]
    program: str | None = None
    root: str | None = None
    seed: int = 0
    until_ms: float | None = 1000.0
    max_delay_us: int = DEFAULT_MAX_DELAY_US
    detectors: dict[str, Any] | None = None
    fail_on: str = "error"
    accept: list[dict[str, str]] = field(default_factory=list)
    check: str | None = None
    finding: dict[str, Any] | None = None
    event_hash: str | None = None
    runs: int | None = None
    strategy: str | None = None
    index_log: list[tuple[int, str, int]] | None = None

    # ---------------------------------------------------------------- files

    def to_json(self) -> dict[str, Any]:
        if self.index_log is not None:
            version, log = 1, [list(e) for e in self.index_log]
        else:
            version, log = REPLAY_VERSION, [[p.actor, p.kind, p.n, a] for p, a in self.log]
        return {
            "format": REPLAY_FORMAT, "version": version, "program": self.program,
            "root": self.root, "seed": self.seed, "until_ms": self.until_ms,
            "max_delay_us": self.max_delay_us, "detectors": self.detectors,
            "fail_on": self.fail_on, "accept": self.accept, "check": self.check,
            "finding": self.finding, "event_hash": self.event_hash, "runs": self.runs,
            "strategy": self.strategy, "log": log,
        }

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> Replay:
        """A replay from decoded JSON, validated first (emu.replay_file: ReplayFileError)."""
        check_replay(d, REPLAY_FORMAT, REPLAY_VERSION)
        if d["version"] == 1:
            log: list[tuple[Point, int]] = []
            index_log: list[tuple[int, str, int]] | None = [
                (int(i), str(kd), int(a)) for i, kd, a in d["log"]]
        else:
            log = [(Point(e[0], e[1], e[2]), e[3]) for e in d["log"]]
            index_log = None
        return cls(log=log, index_log=index_log,
                   program=d.get("program"), root=d.get("root"), seed=d.get("seed", 0),
                   until_ms=d.get("until_ms"), max_delay_us=d.get("max_delay_us",
                                                                  DEFAULT_MAX_DELAY_US),
                   detectors=d.get("detectors"), fail_on=d.get("fail_on", "error"),
                   accept=list(d.get("accept", [])), check=d.get("check"),
                   finding=d.get("finding"), event_hash=d.get("event_hash"),
                   runs=d.get("runs"), strategy=d.get("strategy"))

    # ---------------------------------------------------------------- running

    def spec(self, app_main: Callable[[], Any] | None = None,
             check: Check | None = None) -> RunSpec:
        """The :class:`RunSpec` this replay runs (loading the program and check if not given)."""
        if app_main is None:
            if not self.program:
                raise ValueError("this replay names no program: pass app_main")
            app_main = load_callable(self.program, self.root)
        if check is None and self.check:
            check = load_callable(self.check, self.root)
        dets = from_config(self.detectors) if self.detectors is not None else None
        return RunSpec(app_main, self.until_ms, self.seed, dets, check, self.fail_on,
                       tuple(Accept(**a) for a in self.accept), self.max_delay_us)

    def run(self, app_main: Callable[[], Any] | None = None, *, check: Check | None = None,
            monitors: Iterable[Any] = ()) -> ReplayRun:
        """Run the saved schedule (extra ``monitors``, e.g. a trace recorder, may watch it)."""
        spec = self.spec(app_main, check)
        replayer: Any
        if self.index_log is not None:
            replayer = ReplayStrategy(self.index_log, max_delay_us=self.max_delay_us)
            strat = Plan((), under=replayer)
        else:
            strat = replayer = Plan(self.log, max_delay_us=self.max_delay_us, strict=True)
        k, f = spec.run(strat, monitors)
        try:
            replayer.verify()
        except Exception:  # noqa: BLE001 - divergence is reported, not raised
            pass
        exp = self.expected
        reproduced = (same_failure(exp, f) if exp is not None else f is None) and \
            replayer.diverged is None
        same = self.event_hash is None or k.event_hash() == self.event_hash  # None: not saved
        return ReplayRun(k, f, reproduced, same, replayer.diverged, list(strat.log))

    def upgraded(self, app_main: Callable[[], Any] | None = None, *,
                 check: Check | None = None) -> Replay:
        """This replay in the current version (answers by point), by running it once.

        ValueError unless the run reproduces the saved failure with the saved event hash."""
        if self.index_log is None:
            return self
        r = self.run(app_main, check=check)
        if not r.ok:
            raise ValueError(f"cannot upgrade a replay that does not reproduce: {r}")
        return replace(self, log=r.log, index_log=None)


# ---------------------------------------------------------------------- minimization


def minimize(spec: RunSpec, log: Sequence[tuple[Any, int]], target: Finding, *,
             max_runs: int = 2000, shorten: bool = True) -> tuple[list[tuple[Point, int]], int]:
    """Delta-debug ``log`` ``[(Point, answer), ...]`` to a 1-minimal plan still showing
    ``target``; then (``shorten``) give each kept answer the smallest value that still fails.

    Points are stable (a task's own n-th choice of a kind), so dropping one answer does not
    move another to a different choice point. Returns the plan and the runs spent. The plan is
    1-minimal unless the ``max_runs`` budget ran out first.
    """
    budget = [max_runs]

    def fails(plan: Sequence[tuple[Point, int]]) -> bool:
        if budget[0] <= 0:
            return False
        budget[0] -= 1
        _, f = spec.run(Plan(plan, max_delay_us=spec.max_delay_us))
        return same_failure(target, f)

    items = [(point_of(p), int(a)) for p, a in log]
    if not fails([]):
        items = _ddmin(items, fails)
    else:
        items = []
    # shorten each answer: the smallest that still fails (binary search; each step validated)
    for j in range(len(items) if shorten else 0):
        i, a = items[j]
        lo, hi = 1, a
        while lo < hi and budget[0] > 0:
            mid = (lo + hi) // 2
            trial = items[:j] + [(i, mid)] + items[j + 1:]
            if fails(trial):
                hi = mid
                items = trial
            else:
                lo = mid + 1
    # a shortened answer may make another one unneeded: drop answers until none can go
    j = 0
    while shorten and len(items) > 1 and j < len(items) and budget[0] > 0:
        fewer = items[:j] + items[j + 1:]
        if fails(fewer):
            items, j = fewer, 0
        else:
            j += 1
    return items, max_runs - budget[0]


def _ddmin(items: list[tuple[Point, int]],
           fails: Callable[[list], bool]) -> list[tuple[Point, int]]:
    """Zeller's ddmin: a 1-minimal sublist of ``items`` for which ``fails`` holds."""
    n = 2
    while len(items) >= 2:
        size = max(1, len(items) // n)
        chunks = [items[i:i + size] for i in range(0, len(items), size)]
        for c in chunks:
            if fails(c):
                items, n = c, 2
                break
        else:
            for j in range(len(chunks)):
                rest = [x for i, c in enumerate(chunks) if i != j for x in c]
                if fails(rest):
                    items, n = rest, max(n - 1, 2)
                    break
            else:
                if n >= len(items):
                    break
                n = min(len(items), 2 * n)
    return items


# ---------------------------------------------------------------------- exploration


@dataclass
class ExploreResult:
    """What exploration found: ``failed``, the ``finding``, ``runs`` run, the ``replay``."""

    failed: bool
    finding: Finding | None
    runs: int
    replay: Replay | None
    kernel: Kernel | None = None
    original_choices: int = 0
    minimize_runs: int = 0
    elapsed_s: float = 0.0
    choice_points: int = 0
    warnings: list[Finding] = field(default_factory=list)

    @property
    def runs_per_s(self) -> float:
        return self.runs / self.elapsed_s if self.elapsed_s > 0 else float("inf")

    @property
    def plan(self) -> list[tuple[Point, int]]:
        """The minimized schedule's non-nominal answers ``(Point, answer)``."""
        return list(self.replay.log) if self.replay else []

    def __str__(self) -> str:
        if not self.failed:
            return f"explore: no failure in {self.runs} runs ({self.runs_per_s:.0f} runs/s)"
        assert self.replay is not None
        plan = ", ".join(f"{p}={a}" for p, a in self.replay.log) or "nominal"
        return (f"explore: FAILED after {self.runs} runs\n{self.finding}\nminimal schedule "
                f"({len(self.replay.log)} of {self.original_choices} answers): {plan}")


STRATEGIES = ("pct", "focus", "random")


def make_strategy(strategy: str | Callable[[int], Strategy], run: int, *, seed: int,
                  depth: int, k: int, max_delay_us: int,
                  points: tuple[int, ...] | None = None) -> Strategy:
    """The strategy of run number ``run`` (run 0 is always the nominal schedule).

    "focus" is PCT with its change points among ``points`` (the nominal run's scheduling
    points before operations on objects two or more tasks use: :mod:`emu.focus`)."""
    if run == 0:
        return Perturb((), max_delay_us=max_delay_us)
    s = seed * 1_000_003 + run
    if callable(strategy):
        return strategy(run)
    if strategy == "pct":
        return PCT(s, depth, k=k, max_delay_us=max_delay_us)
    if strategy == "focus":
        return PCT(s, depth, k=k, max_delay_us=max_delay_us, points=points)
    if strategy == "random":
        return Random(s, max_delay_us=max_delay_us)
    raise ValueError(f"unknown strategy {strategy!r}: one of {', '.join(STRATEGIES)} or a "
                     f"factory run -> Strategy")


def explore(app_main: Callable[[], Any], *, runs: int = 1000,
            strategy: str | Callable[[int], Strategy] = "pct", depth: int = 2, seed: int = 0,
            until_ms: float | None = 1000.0, check: Check | None = None,
            detectors: DetectorSet | str | None = "default", accept: Iterable[Accept] = (),
            fail_on: str = "error", max_delay_us: int = DEFAULT_MAX_DELAY_US,
            minimize_failure: bool = True, jobs: int = 1, program: str | None = None,
            progress: Callable[[int, int], None] | None = None,
            kernel_seed: int | None = None, **target_options: Any) -> ExploreResult:
    """Run up to ``runs`` schedules of ``app_main``; stop at the first failure and minimize it.

    ``detectors``: "default" (:func:`emu.detectors.default_detectors`), a DetectorSet, or None
    (kernel findings and ``check`` only: fastest). ``accept`` drops known findings;
    ``fail_on`` is the lowest failing severity ("warning", "error", "failure"). ``jobs > 1``
    runs schedules in that many processes (same result as one). ``program`` names the program
    in the replay file when it cannot be derived from ``app_main``.

    ``app_main`` may also be an exploration target with its own ``explore`` method, such as
    :class:`robot.robot_explore.RobotTarget` (the whole robot: boot once, fork per schedule);
    the same arguments, and ``target_options`` (e.g. ``snapshot="scratch"``), are passed on.
    """
    target_explore = getattr(app_main, "explore", None)
    if target_explore is not None and not inspect.isfunction(app_main):
        return target_explore(runs=runs, strategy=strategy, depth=depth, seed=seed,
                              until_ms=until_ms, check=check, detectors=detectors,
                              accept=accept, fail_on=fail_on, max_delay_us=max_delay_us,
                              minimize_failure=minimize_failure, jobs=jobs, program=program,
                              progress=progress, kernel_seed=kernel_seed, **target_options)
    if target_options:
        raise TypeError(f"explore() of a program got unexpected arguments "
                        f"{sorted(target_options)}")
    t0 = time.perf_counter()
    accept = tuple(accept)
    if detectors == "default":
        detectors = default_detectors(accept=accept)
    elif isinstance(detectors, str):
        raise ValueError(f"detectors must be 'default', a DetectorSet or None, not {detectors!r}")
    spec = RunSpec(app_main, until_ms, seed if kernel_seed is None else kernel_seed, detectors,
                   check, fail_on, accept, max_delay_us)
    profile = InteractionProfile() if strategy == "focus" else None
    kernel, finding = spec.run(Perturb((), max_delay_us=max_delay_us),
                               monitors=[profile] if profile else ())
    n_points = max(1, kernel.n_choices)
    params: dict[str, Any] = {"seed": seed, "depth": depth, "k": n_points,
                              "max_delay_us": max_delay_us}
    if profile is not None:
        params["points"] = profile.points()
    warnings: dict[tuple[str, tuple[str, ...]], Finding] = {}
    fail_run = 0 if finding is not None else None
    done = 1
    if progress:
        progress(done, runs)
    if fail_run is None and runs > 1:
        if jobs > 1:
            fail_run, done = _explore_parallel(spec, strategy, params, runs, jobs, progress)
        else:
            for r in range(1, runs):
                strat = make_strategy(strategy, r, **params)
                kernel, finding = spec.run(strat)
                done = r + 1
                for f in kernel.findings:
                    if f.severity == "warning":
                        warnings.setdefault((f.kind, f.sites), f)
                if progress and (done % 50 == 0 or finding is not None):
                    progress(done, runs)
                if finding is not None:
                    fail_run = r
                    break
    if fail_run is None:
        return ExploreResult(False, None, done, None, kernel, elapsed_s=time.perf_counter() - t0,
                             choice_points=n_points, warnings=list(warnings.values()))
    # re-run the failing schedule here (in the parallel case it ran elsewhere), its answers
    # logged by stable point
    rec = Plan((), under=make_strategy(strategy, fail_run, **params))
    kernel, finding = spec.run(rec)
    assert finding is not None, "exploration is deterministic: the failing run must fail again"
    original = list(rec.log)
    n_min = 0
    if minimize_failure and original:
        plan, n_min = minimize(spec, original, finding)
        small = Plan(plan, max_delay_us=max_delay_us)
        k2, f2 = spec.run(small)
        if same_failure(finding, f2):
            kernel, finding, rec = k2, f2, small
    replay = _replay_of(spec, kernel, finding, rec.log, program or program_spec(app_main),
                        app_main, detectors, strategy, fail_run + 1)
    return ExploreResult(True, finding, fail_run + 1, replay, kernel, len(original), n_min,
                         time.perf_counter() - t0, n_points, list(warnings.values()))


def _replay_of(spec: RunSpec, k: Kernel, f: Finding, log: Sequence[tuple[Point, int]],
               program: str | None, app_main: Any, detectors: DetectorSet | None,
               strategy: Any, runs: int) -> Replay:
    return Replay(
        log=list(log), program=program,
        root=_import_root(app_main), seed=spec.seed, until_ms=spec.until_ms,
        max_delay_us=spec.max_delay_us,
        detectors=detectors.config() if detectors is not None else None,
        fail_on=spec.fail_on, accept=[a.to_json() for a in spec.accept],
        check=program_spec(spec.check) if spec.check is not None else None,
        finding=f.to_json(), event_hash=k.event_hash(), runs=runs,
        strategy=strategy if isinstance(strategy, str) else _name(strategy))


# ---------------------------------------------------------------------- processes

_JOB: tuple[RunSpec, Any, dict[str, Any]] | None = None


def _run_chunk(a: int, b: int) -> tuple[int | None, int]:
    """Worker: run schedules a..b-1; the first failing index (or None) and how many ran."""
    assert _JOB is not None
    spec, strategy, params = _JOB
    for r in range(a, b):
        _, f = spec.run(make_strategy(strategy, r, **params))
        if f is not None:
            return r, r - a + 1
    return None, b - a


def _explore_parallel(spec: RunSpec, strategy: Any, params: dict[str, Any], runs: int,
                      jobs: int, progress: Callable[[int, int], None] | None
                      ) -> tuple[int | None, int]:
    """Schedules 1..runs-1 in ``jobs`` forked processes; the first failing index, runs done."""
    import multiprocessing as mp
    global _JOB
    _JOB = (spec, strategy, params)
    chunk = max(1, min(250, runs // (jobs * 8) or 1))
    starts = list(range(1, runs, chunk))
    results: dict[int, tuple[int | None, int]] = {}
    done = 1
    try:
        with ProcessPoolExecutor(jobs, mp_context=mp.get_context("fork")) as ex:
            pending: dict[Any, int] = {}
            nxt = 0
            first_fail = runs
            while True:
                while nxt < len(starts) and len(pending) < jobs * 2 and starts[nxt] < first_fail:
                    a = starts[nxt]
                    pending[ex.submit(_run_chunk, a, min(runs, a + chunk))] = a
                    nxt += 1
                if not pending:
                    break
                fin, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in fin:
                    a = pending.pop(fut)
                    results[a] = fut.result()
                    done += results[a][1]
                    if results[a][0] is not None:
                        first_fail = min(first_fail, results[a][0])
                if progress:
                    progress(min(done, runs), runs)
                # the earliest failure whose predecessors all finished decides
                for a in starts:
                    if a not in results:
                        break
                    r, _ = results[a]
                    if r is not None:
                        for fut in pending:
                            fut.cancel()
                        return r, r + 1
    finally:
        _JOB = None
    return None, runs
