"""Source sites for reports and lockdep: ``file:line`` of a caller, paths shortened to the
repo-relative part (``services/x.py``)."""

from __future__ import annotations

import sys


def caller_site(depth: int = 2) -> str:
    """``file:line`` of the frame ``depth`` levels above the caller (for reports and lockdep)."""
    f = sys._getframe(depth)
    return f"{_short(f.f_code.co_filename)}:{f.f_lineno}"


def short_path(path: str) -> str:
    """A source path shortened to the repo-relative part used in reports (``services/x.py``)."""
    return _short(path)


def _short(path: str) -> str:
    for marker in ("/services/", "/devices/", "/world/", "/emu/", "/tests/", "/bench/"):
        i = path.rfind(marker)
        if i >= 0:
            return path[i + 1:]
    return path.rsplit("/", 1)[-1]
