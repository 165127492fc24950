"""``bugbot-emu bench NAME``: run one of the benchmarks in ``bench/`` (printed figures)."""

from __future__ import annotations

import argparse
import importlib

from emu.cli import CliError

#: benchmark name -> module in bench/
BENCHMARKS = {
    "kernel": "bench.kernel_bench",
    "trace": "bench.trace_bench",
    "explore": "bench.explore_bench",
    "devices": "bench.devices_bench",
    "world": "bench.world_bench",
    "robot": "bench.robot_bench",
}


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="run a benchmark and print its figures")
    p.add_argument("name", nargs="?", default="kernel", help=", ".join(BENCHMARKS))
    p.add_argument("rest", nargs=argparse.REMAINDER, help="arguments for the benchmark")
    p.set_defaults(func=bench_command)


def bench_command(args: argparse.Namespace) -> int:
    mod_name = BENCHMARKS.get(args.name)
    if mod_name is None:
        raise CliError(f"unknown benchmark {args.name!r}; choose from {', '.join(BENCHMARKS)}")
    try:
        mod = importlib.import_module(mod_name)
    except ModuleNotFoundError as e:
        raise CliError(f"benchmark {args.name!r} is not available in this tree ({e})") from e
    return int(mod.main(args.rest) or 0)
