"""Finding the program a command runs: ``path/to/file.py[:app_main]`` or ``package.module:func``."""

from __future__ import annotations

import importlib
import importlib.util
import os
import sys
from collections.abc import Callable
from typing import Any


class ProgramError(ValueError):
    """The program spec names no loadable app_main."""


def load_program(spec: str) -> Callable[[], Any]:
    """Load the ``app_main`` callable a spec names (default function name ``app_main``)."""
    target, _, func = spec.partition(":")
    func = func or "app_main"
    if target.endswith(".py") or os.sep in target:
        if not os.path.isfile(target):
            raise ProgramError(f"program file not found: {target}")
        _on_path(os.path.dirname(os.path.abspath(target)))  # as `python path/prog.py` does
        name = "_bugbot_prog_" + os.path.splitext(os.path.basename(target))[0]
        mspec = importlib.util.spec_from_file_location(name, target)
        if mspec is None or mspec.loader is None:
            raise ProgramError(f"cannot load program file {target}")
        mod = importlib.util.module_from_spec(mspec)
        sys.modules[name] = mod
        try:
            mspec.loader.exec_module(mod)
        except Exception as e:  # noqa: BLE001 - report any import-time failure clearly
            del sys.modules[name]
            raise ProgramError(f"error while importing {target}: {type(e).__name__}: {e}") from e
    else:
        _on_path(os.getcwd())  # as `python -m module` does
        try:
            mod = importlib.import_module(target)
        except ImportError as e:
            raise ProgramError(f"cannot import module {target!r}: {e}") from e
    fn = getattr(mod, func, None)
    if not callable(fn):
        raise ProgramError(f"{target} has no callable {func!r}")
    return fn


def _on_path(folder: str) -> None:
    """Put ``folder`` first on sys.path (once), so the program's sibling modules import."""
    if folder not in sys.path:
        sys.path.insert(0, folder)
    importlib.invalidate_caches()
