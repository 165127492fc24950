"""C printf formatting for Serial.printf (newlib semantics, ESP32 sizes): ``emu.arduino`` uses it.

`c_format(fmt, *args)` handles the conversions the firmware uses: ``%d %i %u %x %X %c %s %f %%``
with flags ``- 0 + space #``, width, precision and the length modifiers ``h hh l ll z``
(``long`` is 32 bits on the ESP32). Integers are cast as C does (``%u``/``%lu`` of -1 prints
4294967295, ``%d`` of 2**31 prints -2147483648); a bool prints as 0/1; ``%f`` of a NaN or an
infinity prints ``nan``/``inf``. An unsupported conversion raises ValueError naming it.
"""

from __future__ import annotations

import math
import re
from typing import Any

_SPEC = re.compile(r"%([-+ 0#]*)(\d+|\*)?(?:\.(\d+|\*))?(hh|h|ll|l|z|j|t)?([diouxXcsfFeEgG%])")
_BITS = {"hh": 8, "h": 16, None: 32, "l": 32, "ll": 64, "z": 32, "j": 64, "t": 32}


def _c_int(v: Any, bits: int, signed: bool) -> int:
    n = int(v) & ((1 << bits) - 1)
    if signed and n >= 1 << (bits - 1):
        n -= 1 << bits
    return n


def _pad(body: str, flags: str, width: int | None, numeric: bool) -> str:
    if width is None or len(body) >= width:
        return body
    if "-" in flags:
        return body.ljust(width)
    if numeric and "0" in flags:
        sign = body[0] if body[:1] in "+- " else ""
        return sign + body[len(sign):].rjust(width - len(sign), "0")
    return body.rjust(width)


def _one(conv: str, flags: str, width: int | None, prec: int | None, length: str | None,
         arg: Any) -> str:
    if conv in "di":
        n = _c_int(arg, _BITS[length], True)
        body = str(abs(n)) if prec is None else str(abs(n)).rjust(prec, "0")
        sign = "-" if n < 0 else "+" if "+" in flags else " " if " " in flags else ""
        return _pad(sign + body, flags if prec is None else flags.replace("0", ""), width, True)
    if conv in "uxXo":
        n = _c_int(arg, _BITS[length], False)
        body = {"u": str, "x": "{:x}".format, "X": "{:X}".format, "o": "{:o}".format}[conv](n)
        if prec is not None:
            body = body.rjust(prec, "0")
        if "#" in flags and n and conv in "xX":
            body = ("0x" if conv == "x" else "0X") + body
        return _pad(body, flags if prec is None else flags.replace("0", ""), width, True)
    if conv == "c":
        return _pad(chr(_c_int(arg, 8, False)), flags, width, False)
    if conv == "s":
        s = "(null)" if arg is None else str(arg)
        return _pad(s if prec is None else s[:prec], flags, width, False)
    x = float(arg)
    if not math.isfinite(x):
        body = ("nan" if math.isnan(x) else "inf")
        body = body.upper() if conv in "FEG" else body
        if x < 0 or (math.isnan(x) and math.copysign(1.0, x) < 0):
            body = "-" + body
        elif "+" in flags:
            body = "+" + body
        return _pad(body, flags.replace("0", ""), width, False)
    py = "{:" + "".join(f for f in "+ #" if f in flags) + f".{6 if prec is None else prec}{conv}}}"
    return _pad(py.format(x), flags, width, True)


def c_format(fmt: str, *args: Any) -> str:
    """Format ``args`` with the C format string ``fmt`` as newlib's printf does."""
    out: list[str] = []
    pos = 0
    it = iter(args)

    def take(what: str) -> Any:
        try:
            return next(it)
        except StopIteration:
            raise ValueError(f"printf {fmt!r}: missing argument for {what}") from None
    while True:
        i = fmt.find("%", pos)
        if i < 0:
            out.append(fmt[pos:])
            break
        out.append(fmt[pos:i])
        m = _SPEC.match(fmt, i)
        if m is None:
            raise ValueError(f"printf {fmt!r}: unsupported conversion at {fmt[i:i + 6]!r}")
        flags, width, prec, length, conv = m.groups()
        pos = m.end()
        if conv == "%":
            out.append("%")
            continue
        w = int(take("width")) if width == "*" else int(width) if width else None
        p = int(take("precision")) if prec == "*" else int(prec) if prec else None
        if w is not None and w < 0:
            flags, w = flags + "-", -w
        out.append(_one(conv, flags, w, p, length, take(m.group(0))))
    return "".join(out)


__all__ = ["c_format"]
