"""Option types of the command line: each option is checked when it is parsed, before any run.

argparse calls these as ``type=``; a bad value is reported as
``bugbot-emu CMD: error: argument --OPTION: ...`` with exit status 2, not as a traceback (or a
frozen progress bar) later. Times are finite milliseconds of virtual time, at most
``MAX_MS`` (the scenario format's limit on ``duration_ms``).
"""

from __future__ import annotations

import argparse
import math
import os

MAX_MS = 3_600_000.0
"""Longest virtual time an option may ask for: one hour (world/scenario.py MAX_DURATION_MS)."""
MAX_COUNT = 10_000_000
"""Most runs, jobs or depth an option may ask for."""


def _number(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return v


def finite_ms(text: str) -> float:
    """A time in ms: finite, at most MAX_MS (the command checks its sign and says why)."""
    v = _number(text)
    if v > MAX_MS:
        raise argparse.ArgumentTypeError(f"{text!r} ms is more than {MAX_MS:.0f} "
                                         "(one hour of virtual time)")
    return v


def ms(text: str) -> float:
    """A time in ms: finite, in [0, MAX_MS]."""
    v = _number(text)
    if not 0 <= v <= MAX_MS:
        raise argparse.ArgumentTypeError(f"{text!r} ms must be in [0, {MAX_MS:.0f}] "
                                         "(at most one hour of virtual time)")
    return v


def positive_ms(text: str) -> float:
    """A time in ms: finite, in (0, MAX_MS]."""
    if _number(text) <= 0:
        raise argparse.ArgumentTypeError(f"{text!r} ms must be positive")
    return ms(text)


def positive_seconds(text: str) -> float:
    """A wall-clock limit in seconds: finite and positive."""
    v = _number(text)
    if v <= 0:
        raise argparse.ArgumentTypeError(f"{text!r} s must be positive")
    return v


def _whole(text: str, what: str = "a whole number") -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not {what}") from None


def count(text: str) -> int:
    """A whole number in [1, MAX_COUNT] (runs, jobs, depth)."""
    v = _whole(text)
    if not 1 <= v <= MAX_COUNT:
        raise argparse.ArgumentTypeError(f"{text!r} must be in [1, {MAX_COUNT}]")
    return v


def natural(text: str) -> int:
    """A whole number >= 0 (seeds, delays)."""
    v = _whole(text)
    if v < 0:
        raise argparse.ArgumentTypeError(f"{text!r} must not be negative")
    return v


def port(text: str) -> int:
    """A TCP port in 0..65535 (0: any free port)."""
    v = _whole(text, "a port number")
    if not 0 <= v <= 65535:
        raise argparse.ArgumentTypeError(f"port {v} is not in 0..65535 (0: any free port)")
    return v


def speed(text: str) -> float:
    """A pacing factor (virtual seconds per wall second): finite and positive."""
    v = _number(text)
    if v <= 0:
        raise argparse.ArgumentTypeError(f"--speed must be a positive finite number, not {text}")
    return v


def output_path(text: str) -> str:
    """A file to write at the end of a run: its directory must exist and be writable now."""
    if not text:
        raise argparse.ArgumentTypeError("an empty path")
    folder = os.path.dirname(os.path.abspath(text))
    if not os.path.isdir(folder):
        raise argparse.ArgumentTypeError(f"{text!r}: the directory {folder} does not exist")
    if not os.access(folder, os.W_OK):
        raise argparse.ArgumentTypeError(f"{text!r}: the directory {folder} is not writable")
    if os.path.isdir(text):
        raise argparse.ArgumentTypeError(f"{text!r} is a directory")
    return text


def trace_path(text: str) -> str:
    """A trace file whose extension names its format (emu.trace.EXTENSIONS), writable now."""
    from emu.trace import EXTENSIONS
    path = output_path(text)
    if not any(path.lower().endswith(ext) for ext in EXTENSIONS):
        raise argparse.ArgumentTypeError(f"{text!r}: the extension must name the format: "
                                         f"{', '.join(EXTENSIONS)}")
    return path
