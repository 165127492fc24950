"""``bugbot-emu trace`` (run a program with tracing, write the chosen formats) and
``bugbot-emu report`` (the timing report of a recorded ``.bbtrace``)."""

from __future__ import annotations

import argparse
import math
import os
import sys
from typing import Any

from robot.cli import CliError
from robot.cli_args import finite_ms, natural, positive_ms

#: export flag -> (file suffix, exporter function name in emu.trace)
EXPORTS: dict[str, tuple[str, str]] = {
    "perfetto": (".pftrace", "export_perfetto"),
    "json": (".trace.json", "export_chrome_json"),
    "vcd": (".vcd", "export_vcd"),
}


def _ms_to_ns(text: str, what: str) -> int:
    try:
        v = float(text)
    except ValueError:
        raise CliError(f"{what}: {text!r} is not a number of milliseconds") from None
    if not math.isfinite(v):
        raise CliError(f"{what}: {text!r} is not a finite number of milliseconds")
    if v < 0:
        raise CliError(f"{what}: {text!r} must not be negative")
    return int(round(v * 1_000_000))


def parse_window(text: str | None) -> tuple[int, int] | None:
    """``START:END`` in ms -> (start_ns, end_ns)."""
    if text is None:
        return None
    a, sep, b = text.partition(":")
    if not sep:
        raise CliError(f"--window {text!r}: expected START:END in milliseconds, e.g. 10:30")
    lo, hi = _ms_to_ns(a or "0", "--window"), _ms_to_ns(b, "--window")
    if hi <= lo:
        raise CliError(f"--window {text!r}: END must be after START")
    return lo, hi


def parse_periods(items: list[str] | None) -> dict[str, int]:
    """``TASK=MS`` items -> {task: period_ns}."""
    out: dict[str, int] = {}
    for item in items or ():
        name, sep, ms = item.partition("=")
        if not sep or not name:
            raise CliError(f"--period {item!r}: expected TASK=MS, e.g. control=5")
        out[name] = _ms_to_ns(ms, f"--period {name}")
        if out[name] <= 0:
            raise CliError(f"--period {item!r}: the period must be positive")
    return out


def default_name(spec: str) -> str:
    """The base file name for a program spec: the file's or the module's last name."""
    target = spec.partition(":")[0]
    if target.endswith(".py") or os.sep in target:
        return os.path.splitext(os.path.basename(target))[0] or "trace"
    return target.rsplit(".", 1)[-1] or "trace"


def register(subparsers: Any) -> None:
    """Add the ``trace`` and ``report`` subcommands."""
    p = subparsers.add_parser(
        "trace", help="run a program with tracing and write Perfetto/JSON/VCD",
        description="Run PROGRAM (path/to/file.py[:app_main] or package.module:func, or "
                    "'robot' for the emulated robot on --scenario) for --until-ms of virtual "
                    "time with the trace recorder on; writes NAME.bbtrace and the chosen "
                    "exports (Perfetto by default).")
    p.add_argument("program", help="program spec: file.py[:func], module:func, or 'robot'")
    p.add_argument("--scenario", metavar="FILE",
                   help="with 'robot': a scenario TOML file (default: the built-in one)")
    p.add_argument("--until-ms", type=finite_ms, default=1000.0,
                   help="virtual run time (ms)")
    p.add_argument("--seed", type=natural, default=0)
    p.add_argument("--out-dir", default="traces", help="directory for the files (traces/)")
    p.add_argument("--name", help="base file name (default: the program's name)")
    for flag, (suffix, _) in EXPORTS.items():
        p.add_argument(f"--{flag}", nargs="?", const="", default=None, metavar="PATH",
                       help=f"write the {flag} export (default OUT_DIR/NAME{suffix})")
    p.add_argument("--load-bin-ms", type=positive_ms, default=1.0,
                   help="CPU-load counter window in the exports (ms)")
    p.add_argument("--report", action="store_true", help="also print the text report")
    p.set_defaults(func=cmd_trace)

    r = subparsers.add_parser(
        "report", help="timing report of a recorded .bbtrace",
        description="Analyse a .bbtrace: per task activations, period, jitter, response and "
                    "deadline misses; per core load; per lock waits and holds; buses; "
                    "critical sections.")
    r.add_argument("trace", help="a .bbtrace file written by `bugbot-emu trace`")
    r.add_argument("--format", choices=("text", "json"), default="text")
    r.add_argument("--png", metavar="DIR", help="write timeline/jitter/lock-wait PNGs here")
    r.add_argument("--window", metavar="START:END",
                   help="ms range for the timeline plot and a windowed CPU load (default "
                        "plot: the busiest 20 ms after boot, named in the plot's title)")
    r.add_argument("--period", action="append", metavar="TASK=MS",
                   help="expected period of a task (deadline and late-activation check)")
    r.add_argument("--tolerance-ms", default="0", help="slack for late activations (ms)")
    r.add_argument("--load-window-ms", default="10", help="CPU-load window (ms)")
    r.add_argument("--out", metavar="FILE", help="write the report here instead of stdout")
    r.set_defaults(func=cmd_report)


def _run_program(args: argparse.Namespace, path: str) -> tuple[Any, Any]:
    """Run the program spec with a recorder streaming to ``path``; returns (kernel, trace)."""
    from emu.kernel import Kernel
    from emu.program import ProgramError, load_program
    from emu.trace import Recorder
    try:
        app_main = load_program(args.program)
    except ProgramError as e:
        raise CliError(str(e)) from None
    rec = Recorder(path, meta={"program": args.program, "until_ms": args.until_ms})
    k = Kernel(seed=args.seed, monitors=[rec])
    try:
        k.run(app_main, until_ms=args.until_ms)
    finally:
        k.close()
    return k, rec.close()


def _run_robot(args: argparse.Namespace, path: str) -> tuple[Any, Any]:
    """Run the assembled robot on ``--scenario`` with a recorder streaming to ``path``."""
    from emu.trace import Recorder
    from robot.assembly import build_robot
    from robot.robot_run import load_scenario_arg
    scenario = load_scenario_arg(args.scenario)
    rec = Recorder(path, meta={"program": "robot", "scenario": scenario.name,
                               "until_ms": args.until_ms})
    robot = build_robot(scenario, seed=args.seed, monitors=[rec])
    try:
        robot.run(until_ms=args.until_ms)
    finally:
        robot.close()
    return robot.kernel, rec.close()


def cmd_trace(args: argparse.Namespace) -> int:
    """Run with tracing and write the files."""
    import emu.trace as T
    if args.until_ms <= 0:
        raise CliError("--until-ms must be positive")
    if args.load_bin_ms <= 0:
        raise CliError("--load-bin-ms must be positive")
    name = args.name or default_name(args.program)
    try:
        os.makedirs(args.out_dir, exist_ok=True)
    except OSError as e:
        raise CliError(f"cannot create {args.out_dir}: {e.strerror}") from None
    base = os.path.join(args.out_dir, name)
    if args.scenario is not None and args.program != "robot":
        raise CliError("--scenario goes with the program 'robot'")
    run = _run_robot if args.program == "robot" else _run_program
    k, trace = run(args, base + ".bbtrace")
    written = [base + ".bbtrace"]
    chosen = {f: getattr(args, f) for f in EXPORTS if getattr(args, f) is not None}
    if not chosen:
        chosen = {"perfetto": ""}
    bin_ns = int(round(args.load_bin_ms * 1e6))
    for flag, path in chosen.items():
        suffix, fn = EXPORTS[flag]
        path = path or base + suffix
        kw = {} if flag == "vcd" else {"load_bin_ns": bin_ns}
        try:
            written.append(getattr(T, fn)(trace, path, **kw))
        except OSError as e:
            raise CliError(f"cannot write {path}: {e.strerror}") from None
    for p in written:
        print(f"wrote {p}")
    if "perfetto" in chosen:
        print("open the .pftrace in https://ui.perfetto.dev (Open trace file)")
    if args.report:
        print()
        print(T.text_report(T.analyze(trace)), end="")
    if k.failed is not None:
        print(f"the run failed: {k.failed}", file=sys.stderr)
        return 1
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    """Analyse a trace file and print or write the report."""
    from emu.trace import TraceError, analyze, load
    from emu.trace.report import json_report, text_report, write_pngs
    window = parse_window(args.window)
    periods = parse_periods(args.period)
    tol = _ms_to_ns(args.tolerance_ms, "--tolerance-ms")
    win = _ms_to_ns(args.load_window_ms, "--load-window-ms")
    if win <= 0:
        raise CliError("--load-window-ms must be positive")
    try:
        trace = load(args.trace)
        analysis = analyze(trace, periods=periods, tolerance_ns=tol, window_ns=win, span=window)
    except TraceError as e:
        raise CliError(f"{args.trace}: {e}") from None
    text = json_report(analysis) if args.format == "json" else text_report(analysis)
    known = {t["name"] for t in analysis.data["tasks"]} | {t.name for t in trace.tasks}
    unknown = sorted(set(periods) - known)
    if unknown:
        raise CliError(f"--period names no task of the trace: {', '.join(unknown)}")
    if args.out:
        try:
            with open(args.out, "w", encoding="utf-8") as f:
                f.write(text)
        except OSError as e:
            raise CliError(f"cannot write {args.out}: {e.strerror}") from None
    else:
        sys.stdout.write(text)
    if args.png:
        try:
            for p in write_pngs(trace, analysis, args.png, window):
                print(f"wrote {p}", file=sys.stderr)
        except OSError as e:
            raise CliError(f"cannot write plots to {args.png}: {e.strerror}") from None
    return 0
