"""C library number semantics the firmware relies on (atol, atof, strtof, float32, trim).

The firmware converts config values with Arduino `String::toInt/toFloat` (C `atol`/`atof`) and
WebSocket text numbers with `strtof`; these helpers reproduce those rules exactly, on `str`
input, using only the C-locale ASCII character classes (never Python's Unicode ones).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from fractions import Fraction

C_SPACE = " \t\n\v\f\r"
"""Characters C `isspace` accepts in the "C" locale (what Arduino `String::trim` strips)."""

INT32_MAX = 2147483647
FLT_MAX = struct.unpack("<f", b"\xff\xff\x7f\x7f")[0]

_DIGITS = frozenset("0123456789")
_ASCII_LOWER = str.maketrans("ABCDEFGHIJKLMNOPQRSTUVWXYZ", "abcdefghijklmnopqrstuvwxyz")
_NAN_CHARS = frozenset("0123456789abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ_")


def c_trim(s: str) -> str:
    """Strip C whitespace from both ends, as Arduino `String::trim` does."""
    return s.strip(C_SPACE)


def ascii_lower(s: str) -> str:
    """Lower-case A-Z only, as C `tolower` in the "C" locale."""
    return s.translate(_ASCII_LOWER)


def f32(x: float) -> float:
    """Round a Python float to IEEE binary32 (C `float`); overflow gives +-inf as C does."""
    try:
        return struct.unpack("<f", struct.pack("<f", x))[0]
    except OverflowError:
        return math.copysign(math.inf, x)


def to_u32(v: int) -> int:
    """Cast to `uint32_t` (negatives wrap)."""
    return v & 0xFFFFFFFF


def to_u8(v: int) -> int:
    """Cast to `uint8_t` (keeps the low 8 bits)."""
    return v & 0xFF


@dataclass(frozen=True)
class Scan:
    """Result of scanning a number: value, index just past it, overflow, whether any was read."""

    value: int | float
    end: int
    overflow: bool = False
    converted: bool = False


def _skip_space(s: str, i: int) -> int:
    while i < len(s) and s[i] in C_SPACE:
        i += 1
    return i


def scan_long(s: str, start: int = 0) -> Scan:
    """C `atol`/`strtol(.., 10)` with a 32-bit long: spaces, sign, leading digits; none -> 0;
    out of range saturates to LONG_MAX or LONG_MIN (newlib's strtol), so "-2147483648" is
    LONG_MIN exactly and "-2147483649" overflows to it."""
    i = _skip_space(s, start)
    neg = False
    if i < len(s) and s[i] in "+-":
        neg = s[i] == "-"
        i += 1
    j = i
    while j < len(s) and s[j] in _DIGITS:
        j += 1
    if j == i:
        return Scan(0, start)
    digits = s[i:j].lstrip("0") or "0"
    limit = INT32_MAX + 1 if neg else INT32_MAX  # |LONG_MIN| = LONG_MAX + 1
    overflow = len(digits) > 10 or int(digits) > limit
    value = limit if overflow else int(digits)
    return Scan(-value if neg else value, j, overflow, True)


def _scan_float_text(s: str, start: int) -> tuple[str | None, int]:
    """Find the longest C float prefix; return it normalised for Python `float` and its end."""
    i = _skip_space(s, start)
    sign = ""
    if i < len(s) and s[i] in "+-":
        sign = s[i]
        i += 1
    word = ascii_lower(s[i : i + 8])
    if word.startswith("infinity"):
        return sign + "inf", i + 8
    if word.startswith("inf"):
        return sign + "inf", i + 3
    if word.startswith("nan"):
        j = i + 3
        if j < len(s) and s[j] == "(":
            k = j + 1
            while k < len(s) and s[k] in _NAN_CHARS:
                k += 1
            if k < len(s) and s[k] == ")":
                j = k + 1
        return sign + "nan", j
    j = i
    while j < len(s) and s[j] in _DIGITS:
        j += 1
    int_digits = s[i:j]
    frac_digits = ""
    if j < len(s) and s[j] == ".":
        k = j + 1
        while k < len(s) and s[k] in _DIGITS:
            k += 1
        frac_digits = s[j + 1 : k]
        if int_digits or frac_digits:
            j = k
    if not int_digits and not frac_digits:
        return None, start
    exp = ""
    if j < len(s) and s[j] in "eE":
        k = j + 1
        if k < len(s) and s[k] in "+-":
            k += 1
        m = k
        while m < len(s) and s[m] in _DIGITS:
            m += 1
        if m > k:
            exp = s[j:m]
            j = m
    return f"{sign}{int_digits or '0'}.{frac_digits or '0'}{exp}", j


def scan_double(s: str, start: int = 0) -> Scan:
    """C `atof`/`strtod`: decimal or exponent form, inf/nan; no number -> 0.0."""
    text, end = _scan_float_text(s, start)
    if text is None:
        return Scan(0.0, start)
    return Scan(_py_float(text), end, False, True)


def scan_float(s: str, start: int = 0) -> Scan:
    """C `strtof`: like `scan_double` but rounded once, directly to binary32."""
    text, end = _scan_float_text(s, start)
    if text is None:
        return Scan(0.0, start)
    return Scan(_decimal_to_f32(text), end, False, True)


def _py_float(text: str) -> float:
    """Convert a normalised decimal text to the nearest double (huge exponents saturate)."""
    mant, _, exp = text.lower().partition("e")
    if exp and len(exp.lstrip("+-").lstrip("0")) > 6:
        neg_exp = exp.startswith("-")
        zero = mant.strip("+-.0") == ""
        if neg_exp or zero:
            return -0.0 if mant.startswith("-") else 0.0
        return -math.inf if mant.startswith("-") else math.inf
    return float(text)


def _decimal_to_f32(text: str) -> float:
    """Round a decimal text to binary32 exactly (no double rounding), as strtof does."""
    if text.lstrip("+-") in ("inf", "nan"):
        return float(text)
    neg = text.startswith("-")
    body = text.lstrip("+-").lower()
    mant, _, exp_text = body.partition("e")
    int_part, _, frac_part = mant.partition(".")
    digits = (int_part + frac_part).lstrip("0")
    sign = -1.0 if neg else 1.0
    if not digits:
        return math.copysign(0.0, sign)
    exp_text = exp_text or "0"
    if len(exp_text.lstrip("+-").lstrip("0")) > 6:
        huge = not exp_text.startswith("-")
        return math.copysign(math.inf if huge else 0.0, sign)
    e10 = int(exp_text) - len(frac_part)  # value = int(digits) * 10**e10
    magnitude = len(digits) + e10  # value lies in [10**(magnitude-1), 10**magnitude)
    if magnitude > 40:
        return math.copysign(math.inf, sign)
    if magnitude < -46:
        return math.copysign(0.0, sign)
    if len(digits) > 200:  # keep a sticky digit: enough for correct rounding to binary32
        sticky = "1" if digits[200:].strip("0") else "0"
        e10 += len(digits) - 201
        digits = digits[:200] + sticky
    value = Fraction(int(digits)) * (Fraction(10) ** e10)
    return math.copysign(_round_fraction_f32(value), sign)


def _round_fraction_f32(x: Fraction) -> float:
    """Round a positive rational to the nearest binary32 (ties to even), as a double."""
    num, den = x.numerator, x.denominator
    e = num.bit_length() - den.bit_length()
    if (Fraction(2) ** e) > x:
        e -= 1
    shift = 23 - e if e >= -126 else 149
    scaled = x * (Fraction(2) ** shift)
    q, r = divmod(scaled.numerator, scaled.denominator)
    twice = 2 * r
    if twice > scaled.denominator or (twice == scaled.denominator and q & 1):
        q += 1
    result = math.ldexp(q, -shift)
    return math.inf if result > FLT_MAX else result
