"""C float semantics of the ESP32-S3 build: float->integer casts, lroundf, constrain, min/max.

Floats never trap on the chip: a NaN or an out-of-range value converts to *some* integer and the
firmware carries on with it, where Python's `int()` raises. The rules here are the chip's:

- `(int32_t)f` / `(long)f` compile to the FPU's TRUNC.S (and `(int32_t)d` to libgcc's
  `__fixdfsi`, as the S3 has no double FPU): round toward zero, saturate to INT32_MIN/INT32_MAX,
  NaN -> INT32_MAX (0x7fffffff) whatever its sign.
- `(uint32_t)f` is UTRUNC.S (`__fixunsdfsi` for doubles): NaN and values >= 2^32 -> 0xffffffff;
  a negative value converts as the signed cast does, wrapped (-1.5 -> 0xffffffff), values
  <= -2^31 -> 0x80000000.
- A cast to a narrower type converts through the 32-bit instruction of the same signedness and
  keeps the low bits, as GCC emits it (uint16_t/uint8_t via UTRUNC.S, int16_t/int8_t via TRUNC.S).
- `lroundf` is newlib's (libm/common/sf_lround.c): exact on the binary32 bits, half away from
  zero, and `(long)x` (TRUNC.S) once |x| >= 2^31, so `lroundf(NaN)` is 0x7fffffff.
- Arduino's `constrain` macro and `std::min`/`std::max` are comparisons: a NaN argument passes
  through or wins as the comparison order says; `fminf`/`fmaxf` return the non-NaN operand.
"""

from __future__ import annotations

import struct

INT32_MIN = -0x80000000
INT32_MAX = 0x7FFFFFFF
UINT32_MAX = 0xFFFFFFFF

_F32 = struct.Struct("<f")
_U32 = struct.Struct("<I")


def f32_bits(x: float) -> int:
    """The binary32 bit pattern of `x` rounded to float (overflow gives +-inf, as C does)."""
    try:
        return _U32.unpack(_F32.pack(x))[0]
    except OverflowError:
        return 0xFF800000 if x < 0 else 0x7F800000


def to_int32(x: float) -> int:
    """`(int32_t)x`: truncate toward zero, saturate, NaN -> INT32_MAX (TRUNC.S, __fixdfsi)."""
    if x != x:
        return INT32_MAX
    if x >= 2147483648.0:
        return INT32_MAX
    if x <= -2147483648.0:
        return INT32_MIN
    return int(x)


def to_uint32(x: float) -> int:
    """`(uint32_t)x`: NaN and >= 2^32 -> 0xffffffff; negatives as the signed cast, wrapped."""
    if x != x or x >= 4294967296.0:
        return UINT32_MAX
    if x < 0.0:
        return to_int32(x) & UINT32_MAX
    return int(x)


def to_uint16(x: float) -> int:
    """`(uint16_t)x`: the uint32 conversion's low 16 bits (NaN -> 0xffff)."""
    return to_uint32(x) & 0xFFFF


def to_uint8(x: float) -> int:
    """`(uint8_t)x`: the uint32 conversion's low 8 bits (NaN -> 0xff)."""
    return to_uint32(x) & 0xFF


def to_int16(x: float) -> int:
    """`(int16_t)x`: the int32 conversion's low 16 bits, sign-extended (NaN -> -1)."""
    v = to_int32(x) & 0xFFFF
    return v - 0x10000 if v & 0x8000 else v


def to_int8(x: float) -> int:
    """`(int8_t)x`: the int32 conversion's low 8 bits, sign-extended (NaN -> -1)."""
    v = to_int32(x) & 0xFF
    return v - 0x100 if v & 0x80 else v


def lroundf(x: float) -> int:
    """newlib `lroundf` on `x` rounded to binary32: half away from zero; NaN/huge via TRUNC.S."""
    w = f32_bits(x)
    exponent = ((w & 0x7F800000) >> 23) - 127
    sign = -1 if w & 0x80000000 else 1
    mant = (w & 0x7FFFFF) | 0x800000
    if exponent >= 31:  # |x| >= 2^31, inf or NaN: return (long) x
        return to_int32(_F32.unpack(_U32.pack(w))[0])
    if exponent < 0:
        return 0 if exponent < -1 else sign
    if exponent >= 23:
        result = mant << (exponent - 23)
    else:
        result = (mant + (0x400000 >> exponent)) >> (23 - exponent)
    return sign * result


def constrain(amt: float, low: float, high: float) -> float:
    """Arduino `constrain(amt, low, high)`: `amt < low ? low : (amt > high ? high : amt)`."""
    return low if amt < low else high if amt > high else amt


def c_min(a: float, b: float) -> float:
    """`std::min(a, b)`: `b < a ? b : a` (a NaN `a` is kept, a NaN `b` is not taken)."""
    return b if b < a else a


def c_max(a: float, b: float) -> float:
    """`std::max(a, b)`: `a < b ? b : a` (a NaN `a` is kept, a NaN `b` is not taken)."""
    return b if a < b else a


def fminf(a: float, b: float) -> float:
    """C `fminf`: the smaller operand; if one is NaN, the other."""
    if a != a:
        return b
    if b != b:
        return a
    return b if b < a else a


def fmaxf(a: float, b: float) -> float:
    """C `fmaxf`: the larger operand; if one is NaN, the other."""
    if a != a:
        return b
    if b != b:
        return a
    return b if b > a else a
