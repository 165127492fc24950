"""Config value conversion and formatting per key type (ConfigService.cpp:13-19, :158-276).

Converting never validates ranges (the firmware has none); it reports, besides the value, notes
on anything the text lost on the way (trailing junk, wrap, overflow), so the loader can warn.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from services.config.app_config import KeySpec, ValueType
from services.config.c_numbers import ascii_lower, f32, scan_double, scan_long, to_u8, to_u32

TRUE_WORDS = frozenset({"1", "true", "yes", "on"})
FALSE_WORDS = frozenset({"0", "false", "no", "off"})


@dataclass(frozen=True)
class Conversion:
    """A converted value; `applied` False means the field keeps its previous value."""

    value: bool | int | float | str | None
    applied: bool = True
    notes: tuple[str, ...] = ()


def parse_bool(text: str) -> bool | None:
    """Case-insensitive 1/true/yes/on or 0/false/no/off; anything else (incl. empty) -> None."""
    word = ascii_lower(text)
    if word in TRUE_WORDS:
        return True
    if word in FALSE_WORDS:
        return False
    return None


def _convert_bool(text: str) -> Conversion:
    value = parse_bool(text)
    if value is None:
        return Conversion(None, applied=False,
                          notes=("not a bool (1/true/yes/on, 0/false/no/off), value unchanged",))
    return Conversion(value)


def _scan_notes(text: str, converted: bool, end: int) -> list[str]:
    """What a strtol/strtod scan of ``text`` lost: all of it, or the text after ``end``."""
    if text == "":
        return ["empty value"]
    if not converted:
        return ["not a number"]
    if end < len(text):
        return [f"trailing text {text[end:]!r} ignored"]
    return []


def _int_notes(text: str) -> tuple[int, list[str]]:
    scan = scan_long(text)
    notes = _scan_notes(text, scan.converted, scan.end)
    if scan.overflow:
        notes.append("outside the int32 range, clamped")
    return int(scan.value), notes


def _convert_u32(text: str) -> Conversion:
    value, notes = _int_notes(text)
    if value < 0:
        notes.append("negative, wraps as uint32")
    return Conversion(to_u32(value), notes=tuple(notes))


def _convert_u8(text: str) -> Conversion:
    value, notes = _int_notes(text)
    if not 0 <= value <= 255:
        notes.append("outside 0..255, low 8 bits kept")
    return Conversion(to_u8(value), notes=tuple(notes))


def _convert_f32(text: str) -> Conversion:
    scan = scan_double(text)
    notes = _scan_notes(text, scan.converted, scan.end)
    value = f32(float(scan.value))
    if math.isinf(value) and not math.isinf(float(scan.value)):
        notes.append("too large for a float")
    return Conversion(value, notes=tuple(notes))


def _convert_str(text: str) -> Conversion:
    return Conversion(text)


CONVERTERS: dict[ValueType, Callable[[str], Conversion]] = {
    ValueType.BOOL: _convert_bool,
    ValueType.U32: _convert_u32,
    ValueType.U8: _convert_u8,
    ValueType.F32: _convert_f32,
    ValueType.STR: _convert_str,
}


def convert(spec: KeySpec, text: str) -> Conversion:
    """Convert a trimmed value text for `spec` exactly as the firmware does."""
    return CONVERTERS[spec.type](text)


def _fmt_float(value: float, decimals: int | None) -> str:
    return f"{value:.{decimals if decimals is not None else 3}f}"


FORMATTERS: dict[ValueType, Callable[[object, int | None], str]] = {
    ValueType.BOOL: lambda v, d: "1" if v else "0",
    ValueType.U32: lambda v, d: str(to_u32(int(v))),  # type: ignore[call-overload]
    ValueType.U8: lambda v, d: str(to_u8(int(v))),  # type: ignore[call-overload]
    ValueType.F32: lambda v, d: _fmt_float(float(v), d),  # type: ignore[arg-type]
    ValueType.STR: lambda v, d: str(v),
}


def format_value(spec: KeySpec, value: object) -> str:
    """Text written for a value: bools 1/0, integers decimal, floats fixed decimals, raw strings."""
    return FORMATTERS[spec.type](value, spec.decimals)
