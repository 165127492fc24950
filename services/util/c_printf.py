"""The firmware's ``Serial.printf`` with C semantics (the formatting is :mod:`emu.c_printf`)."""

from __future__ import annotations

from typing import Any

from emu.arduino import Serial
from emu.c_printf import c_format


def serial_printf(fmt: str, *args: Any) -> int:
    """``Serial.printf(fmt, ...)`` with C formatting (the line ends as ``fmt`` does)."""
    return Serial.print(c_format(fmt, *args))


__all__ = ["c_format", "serial_printf"]
