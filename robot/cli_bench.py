"""``bugbot-emu bench NAME``: run one of the benchmarks in ``bench/`` (printed figures)."""

from __future__ import annotations

import argparse
import importlib
import sys
from pathlib import Path
from types import ModuleType

from robot.cli import CliError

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
    return int(_load(args.name, mod_name).main(args.rest) or 0)


def _load(name: str, mod_name: str) -> ModuleType:
    """Import a benchmark module from ``bench/`` beside the ``emu`` package (the source tree:
    benchmarks are not installed), whatever the current directory."""
    root = str(Path(__file__).resolve().parent.parent)
    if (Path(root) / "bench" / "__init__.py").is_file() and root not in sys.path:
        sys.path.append(root)
    try:
        return importlib.import_module(mod_name)
    except ModuleNotFoundError as e:
        if e.name not in ("bench", mod_name):
            raise
        raise CliError(f"benchmark {name!r} needs the source tree's bench/ folder, which "
                       f"is not beside {root}/emu") from e
