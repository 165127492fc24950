"""The ``bugbot-emu`` command line: one entry point, a subcommand per job."""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

#: Modules that add subcommands; each has ``register(subparsers)`` adding its parsers, whose
#: ``func(args) -> int`` runs the command. A module missing from a partial tree is skipped.
SUBCOMMAND_MODULES = (
    "robot.cli_run",
    "robot.cli_trace",
    "robot.cli_explore",
    "robot.cli_bench",
    "robot.cli_serve",
)


class CliError(Exception):
    """A user error on the command line: printed as ``bugbot-emu: error: ...``, exit 2."""


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="bugbot-emu",
        description="The BugBot firmware emulator: run the robot, trace it, explore schedules.")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    for name in SUBCOMMAND_MODULES:
        try:
            mod = importlib.import_module(name)
        except ModuleNotFoundError as e:
            if e.name is not None and (name == e.name or name.startswith(e.name + ".")):
                continue  # the module (or its package, e.g. robot/ before a reinstall) is absent
            raise
        mod.register(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except CliError as e:
        print(f"bugbot-emu: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    # the subcommands raise robot.cli.CliError: run main from that module, not this __main__ copy
    from robot.cli import main as _main
    sys.exit(_main())
