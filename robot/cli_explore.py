"""The ``explore`` and ``replay`` subcommands: find, minimize and repeat a failing schedule."""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import time
from typing import Any

from emu.detectors import DETECTORS, Accept, default_detectors
from emu.explore import STRATEGIES
from emu.strategies import DEFAULT_MAX_DELAY_US
from robot.cli_args import count, ms, natural, output_path, positive_ms, positive_seconds


def register(subparsers: Any) -> None:
    """Add the ``explore`` and ``replay`` subcommands."""
    p = subparsers.add_parser("explore", help="run many schedules of a program, minimize a failure",
                              description=__doc__)
    p.add_argument("program", help="path/to/file.py[:app_main], package.module:function, or "
                   "'robot' (the whole robot: see the robot options)")
    p.add_argument("--runs", type=count, default=None,
                   help="schedules to run (default 1000; 100 for the robot)")
    p.add_argument("--strategy", choices=STRATEGIES, default="pct",
                   help="pct (default), focus (PCT aimed at shared objects) or random")
    p.add_argument("--depth", type=count, default=2, help="PCT depth (default 2)")
    p.add_argument("--seed", type=natural, default=0)
    p.add_argument("--until-ms", type=positive_ms, default=1000.0, help="virtual time per run")
    p.add_argument("--max-delay-us", type=natural, default=DEFAULT_MAX_DELAY_US)
    p.add_argument("--check", help="module:function called on the finished kernel (False or "
                   "AssertionError = failure)")
    p.add_argument("--no", action="append", default=[], metavar="DETECTOR",
                   choices=list(DETECTORS), help="turn a detector off (repeatable)")
    p.add_argument("--no-detectors", action="store_true", help="kernel findings and check only")
    p.add_argument("--accept", action="append", default=[], metavar="KIND[@SITE]",
                   help="accept a known finding (glob patterns; repeatable)")
    p.add_argument("--fail-on", choices=("warning", "error", "failure"), default="error")
    p.add_argument("--jobs", "-j", type=count, default=1, help="processes (default 1)")
    p.add_argument("--out", "-o", default="replay.json", help="replay file to write on failure")
    p.add_argument("--no-minimize", action="store_true")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress bar")
    g = p.add_argument_group("robot", "explore the whole robot: boot once (nominal) to "
                             "--after-ms, then each schedule's window in a forked child")
    g.add_argument("--scenario", help="scenario TOML (default: the built-in one)")
    g.add_argument("--after-ms", type=ms, default=4000.0,
                   help="virtual time the nominal boot runs before the window (default 4000)")
    g.add_argument("--window-ms", type=positive_ms, default=500.0,
                   help="virtual time each schedule explores (default 500)")
    g.add_argument("--fix", action="append", default=[], metavar="NAME",
                   help="turn a hazard fix option on (repeatable; bugbot-emu run --fix list)")
    g.add_argument("--robot-seed", type=natural, default=None, help="the scenario's seed override")
    g.add_argument("--profile", default=None,
                   help="firmware build profile (services/profiles.py; default: the scenario's)")
    g.add_argument("--rig", metavar="MODULE:FUNCTION",
                   help="called with the built robot before it boots (a test rig)")
    g.add_argument("--snapshot", choices=("auto", "fork", "scratch"), default="auto",
                   help="fork children from one boot per worker (default where available) or "
                   "run every schedule from scratch")
    g.add_argument("--cluster", metavar="ADDRESS",
                   help="run the -j workers as Ray actors at this address ('auto', 'local', "
                   "'ray://host:10001'; needs the optional ray package)")
    g.add_argument("--timeout-s", type=positive_seconds, default=600.0,
                   help="wall-clock limit of one forked schedule (a hung child is killed)")
    p.set_defaults(func=cmd_explore)

    r = subparsers.add_parser(
        "replay", help="replay a saved schedule and check it reproduces",
        description="Replay a schedule saved by explore or a race test and check that it "
        "reproduces (exit 0), or not (exit 3). A replay file names a program (file.py:func or "
        "module:func) that replay imports and runs, with this process's rights: treat a replay "
        "file like code and replay only files you trust.")
    r.add_argument("file", help="a replay file written by explore or a race test (it names a "
                   "program that is imported and run)")
    r.add_argument("--program", help="override the program spec saved in the file")
    r.add_argument("--trace", metavar="PATH", type=output_path,
                   help="also write a trace of the run (needs emu.trace): .json Chrome, .vcd, "
                   ".pftrace Perfetto, else the recorder's own .bbtrace stream")
    r.set_defaults(func=cmd_replay)


class Progress:
    """A one-line progress bar on stderr: runs done, rate, elapsed."""

    def __init__(self, enabled: bool = True, width: int = 30) -> None:
        self.enabled = enabled and sys.stderr is not None
        self.width = width
        self.t0 = time.perf_counter()

    def __call__(self, done: int, total: int) -> None:
        if not self.enabled:
            return
        frac = done / total if total else 1.0
        fill = int(frac * self.width)
        dt = time.perf_counter() - self.t0
        rate = done / dt if dt > 0 else 0.0
        sys.stderr.write(f"\r[{'#' * fill}{'.' * (self.width - fill)}] {done}/{total} runs "
                         f"{rate:,.0f}/s {dt:.1f}s ")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")
            sys.stderr.flush()


def cmd_explore(args: argparse.Namespace) -> int:
    from emu.explore import explore, load_callable
    from emu.program import ProgramError, load_program
    from robot.cli import CliError
    if args.program == "robot":
        return cmd_explore_robot(args)
    if args.runs is None:
        args.runs = 1000
    try:
        app_main = load_program(args.program)
        check = load_callable(args.check) if args.check else None
    except ProgramError as e:
        raise CliError(str(e)) from e
    accept = [Accept.parse(a) for a in args.accept]
    dets = None if args.no_detectors else default_detectors(disable=args.no, accept=accept)
    bar = Progress(not args.quiet)
    try:
        res = explore(app_main, runs=args.runs, strategy=args.strategy, depth=args.depth,
                      seed=args.seed, until_ms=args.until_ms, check=check, detectors=dets,
                      accept=accept, fail_on=args.fail_on, max_delay_us=args.max_delay_us,
                      minimize_failure=not args.no_minimize, jobs=args.jobs,
                      program=args.program, progress=bar)
    finally:
        bar.close()
    return _report(res, args.out)


def cmd_explore_robot(args: argparse.Namespace) -> int:
    """``explore robot``: the robot's schedules, each window forked from one boot per worker."""
    from emu.explore import explore, load_callable
    from emu.program import ProgramError
    from robot.cli import CliError
    from robot.robot_explore import KNOWN_FINDINGS, RobotTarget, robot_detectors
    if args.runs is None:
        args.runs = 100
    if args.runs < 1:
        raise CliError(f"--runs must be >= 1, not {args.runs}")
    if args.jobs < 1:
        raise CliError(f"--jobs must be >= 1, not {args.jobs}")
    fixes = [p.strip() for f in args.fix for p in f.split(",") if p.strip()]
    try:
        check = load_callable(args.check) if args.check else None
        rig = load_callable(args.rig) if args.rig else None
        target = RobotTarget(args.scenario, tuple(fixes), args.robot_seed, args.after_ms,
                             args.window_ms, check, rig, profile=args.profile)
    except (ProgramError, ValueError) as e:
        raise CliError(str(e)) from e
    known = {k.name for k in KNOWN_FINDINGS} | {"known"}
    accept: list[Any] = [a if a in known else Accept.parse(a) for a in args.accept]
    plain = [a for a in accept if isinstance(a, Accept)]
    dets = None if args.no_detectors else robot_detectors(disable=args.no, accept=plain)
    bar = Progress(not args.quiet)
    try:
        res = explore(target, runs=args.runs, strategy=args.strategy, depth=args.depth,
                      seed=args.seed, detectors=dets, accept=accept, fail_on=args.fail_on,
                      max_delay_us=args.max_delay_us, minimize_failure=not args.no_minimize,
                      jobs=args.jobs, progress=bar, snapshot=args.snapshot,
                      timeout_s=args.timeout_s, cluster=args.cluster)
    except ValueError as e:
        raise CliError(str(e)) from e
    except RuntimeError as e:  # robot.cluster.ClusterUnavailable: Ray missing or not starting
        if type(e).__name__ != "ClusterUnavailable":
            raise
        raise CliError(str(e)) from e
    finally:
        bar.close()
    return _report(res, args.out)


def _report(res: Any, out: str) -> int:
    """Print an exploration's result and warnings; save a failure's replay. The exit status."""
    print(res)
    for w in res.warnings[:10]:
        print(f"warning: {w}")
    if not res.failed:
        return 0
    if res.replay is not None:
        path = res.replay.save(out)
        print(f"replay: bugbot-emu replay {path}")
    return 1


def cmd_replay(args: argparse.Namespace) -> int:
    from emu.explore import Replay
    from emu.program import ProgramError
    from robot.cli import CliError
    if _is_robot_replay(args.file):
        return cmd_replay_robot(args)
    try:
        rep = Replay.load(args.file)
    except OSError as e:
        raise CliError(f"cannot read replay {args.file}: {e.strerror or e}") from None
    except ValueError as e:  # ReplayFileError names the field
        raise CliError(f"bad replay file {args.file}: {e}") from None
    if args.program:
        rep.program = args.program
    if not rep.program:
        raise CliError(f"replay {args.file} names no program: give --program")
    recorder = _trace_recorder(args.trace) if args.trace else None
    monitors: list[Any] = [recorder] if recorder is not None else []
    try:
        run = rep.run(monitors=monitors)
    except ProgramError as e:
        raise CliError(str(e)) from e
    print(f"program: {rep.program}  seed: {rep.seed}  until: {rep.until_ms} ms  "
          f"choices: {len(rep.log)}")
    return _replay_done(run, recorder, args.trace, "")


def _is_robot_replay(path: str) -> bool:
    """Whether ``path`` is a robot replay file (its "target" field is "robot")."""
    import json
    try:
        with open(path) as f:
            d = json.load(f)
    except (OSError, ValueError, RecursionError):
        return False  # the program replay loader reports what is wrong with it
    return isinstance(d, dict) and d.get("target") == "robot"


def cmd_replay_robot(args: argparse.Namespace) -> int:
    """Replay a robot schedule from scratch (boot, window) and check it reproduces."""
    from emu.program import ProgramError
    from robot.cli import CliError
    from robot.robot_explore import RobotReplay
    if args.program:
        raise CliError("--program does not apply to a robot replay file")
    try:
        rep = RobotReplay.load(args.file)
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise CliError(f"cannot read replay {args.file}: {e}") from e
    recorder = _trace_recorder(args.trace) if args.trace else None
    monitors: list[Any] = [recorder] if recorder is not None else []
    try:
        run = rep.run(monitors=monitors, base_dir=os.path.dirname(os.path.abspath(args.file)))
    except (ProgramError, ValueError) as e:
        raise CliError(str(e)) from e
    print(f"robot: scenario {rep.scenario or 'default'}  profile {rep.profile or 'default'}  "
          f"fixes {','.join(rep.fixes) or 'none'}"
          f"  window {rep.after_ms:g}+{rep.window_ms:g} ms  choices: {len(rep.log)}")
    return _replay_done(run, recorder, args.trace, " (the window)")


#: Trace file suffixes written by an exporter of emu.trace (module, function); others are the
#: recorder's own stream.
TRACE_EXPORTERS = {
    ".json": ("emu.trace.chrome_json", "export_chrome_json"),
    ".vcd": ("emu.trace.vcd_export", "export_vcd"),
    ".pftrace": ("emu.trace.perfetto_export", "export_perfetto"),
    ".perfetto-trace": ("emu.trace.perfetto_export", "export_perfetto"),
}


def _replay_done(run: Any, recorder: Any, trace: str | None, what: str) -> int:
    """Print a replay's run, write its trace (``what`` says what it covers); the exit code."""
    print(run)
    if recorder is not None and trace:
        _write_trace(recorder, trace)
        print(f"trace: {trace}{what}")
    return 0 if run.ok else 3


def _trace_recorder(path: str) -> Any:
    """A recorder from emu.trace (built separately; imported only when a trace is asked for)."""
    from robot.cli import CliError
    try:
        rec = importlib.import_module("emu.trace.recorder")
    except ModuleNotFoundError as e:
        raise CliError("--trace needs emu.trace, which this tree does not have") from e
    stream = None if os.path.splitext(path)[1] in TRACE_EXPORTERS else path
    return rec.Recorder(stream, meta={"source": "replay"})


def _write_trace(recorder: Any, path: str) -> None:
    """Close the recording; export it when the suffix names a format."""
    trace = recorder.close()
    exporter = TRACE_EXPORTERS.get(os.path.splitext(path)[1])
    if exporter is not None:
        mod, fn = exporter
        getattr(importlib.import_module(mod), fn)(trace, path)
