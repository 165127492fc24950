"""``bugbot-emu run``: the main job. Runs the emulated robot on a scenario, or the kernel demo."""

from __future__ import annotations

import argparse
import importlib.util
import sys
import time

from robot.cli import CliError
from robot.cli_args import finite_ms, output_path, trace_path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="run the emulated robot (default scenario) or the kernel demo")
    p.add_argument("--demo", action="store_true", help="run the small built-in kernel demo")
    p.add_argument("--scenario", metavar="FILE", help="a scenario TOML file (default: built-in)")
    p.add_argument("--duration-ms", type=finite_ms, default=None,
                   help="virtual time to run (default: the scenario's duration; demo 2000)")
    p.add_argument("--seed", type=int, default=None,
                   help="seed of every random draw (default: the scenario's)")
    p.add_argument("--fix", action="append", default=[], metavar="NAME",
                   help="enable a firmware fix option (repeatable; 'list' lists them)")
    p.add_argument("--profile", default=None, metavar="NAME",
                   help="firmware build profile: seed (everything the seed architecture runs) "
                   "or shipped (exactly what the public main.cpp starts); default: the "
                   "scenario's 'profile' key, else seed")
    p.add_argument("--trace", metavar="PATH", type=trace_path,
                   help="write a trace of the run, in the format its extension names: "
                   ".pftrace/.perfetto-trace/.pb Perfetto, .json Chrome, .vcd, .bbtrace native")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--summary-json", metavar="PATH", type=output_path,
                   help="also write the whole summary as JSON")
    p.add_argument("--plot", metavar="PNG", type=output_path,
                   help="draw the true and estimated trajectories, the tag sightings and the "
                   "final occupancy map into one PNG")
    p.set_defaults(func=run_command)


def run_command(args: argparse.Namespace) -> int:
    if args.duration_ms is not None and args.duration_ms <= 0:
        raise CliError(f"--duration-ms must be positive, not {args.duration_ms}")
    if args.demo or importlib.util.find_spec("services.main") is None:
        return run_demo(args)
    from robot.robot_run import run_robot
    return run_robot(args)


def run_demo(args: argparse.Namespace) -> int:
    from emu import Kernel
    from emu.demo import demo_app_main

    duration = args.duration_ms or 2000.0
    stats: dict = {}
    k = Kernel(seed=args.seed or 0)
    t0 = time.perf_counter()
    k.run(lambda: demo_app_main(stats), until_ms=duration)
    wall = time.perf_counter() - t0
    for t, line in zip(k.log_times, k.log, strict=True):
        print(f"{t / 1e6:10.3f} ms | {line}")
    print(f"\nkernel demo: {duration:.0f} ms virtual in {wall:.3f} s wall "
          f"({duration / 1000 / max(wall, 1e-9):.1f}x real time)")
    for name, s in sorted(stats.items()):
        print(f"  {name:8s} activations {s['runs']:5d}  overruns {s['overruns']:4d}")
    for f in k.findings:
        print(f"  finding: {f}")
    sys.stdout.flush()
    return 1 if k.failed else 0
