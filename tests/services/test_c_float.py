"""services/util/c_float: the ESP32-S3's float->integer casts, lroundf, constrain and min/max."""

from __future__ import annotations

import math
import struct
from fractions import Fraction

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from services.config.c_numbers import f32
from services.util.c_float import (
    INT32_MAX,
    INT32_MIN,
    UINT32_MAX,
    c_max,
    c_min,
    constrain,
    fmaxf,
    fminf,
    lroundf,
    to_int8,
    to_int16,
    to_int32,
    to_uint8,
    to_uint16,
    to_uint32,
)

NAN = math.nan
NEG_NAN = -math.nan
INF = math.inf
FAST = settings(max_examples=400, deadline=None)
floats32 = st.floats(width=32, allow_nan=True, allow_infinity=True)


@pytest.mark.parametrize("x, want", [
    (NAN, INT32_MAX), (NEG_NAN, INT32_MAX), (INF, INT32_MAX), (-INF, INT32_MIN),
    (0.0, 0), (-0.0, 0), (0.99, 0), (-0.99, 0), (1.5, 1), (-1.5, -1), (-2.5, -2),
    (2147483520.0, 2147483520), (2147483648.0, INT32_MAX), (3e9, INT32_MAX),
    (-2147483648.0, INT32_MIN), (-3e9, INT32_MIN), (1e300, INT32_MAX), (-1e300, INT32_MIN),
])
def test_to_int32_truncates_and_saturates_nan_is_int_max(x, want):
    assert to_int32(x) == want


@pytest.mark.parametrize("x, want", [
    (NAN, UINT32_MAX), (NEG_NAN, UINT32_MAX), (INF, UINT32_MAX), (-INF, 0x80000000),
    (4294967040.0, 4294967040), (4294967296.0, UINT32_MAX), (3e9, 3000000000),
    (-0.5, 0), (-1.5, 0xFFFFFFFF), (-5.9, 0xFFFFFFFB), (-3e9, 0x80000000), (12.7, 12),
])
def test_to_uint32_like_utrunc(x, want):
    assert to_uint32(x) == want


def test_narrow_casts_keep_the_low_bits():
    assert to_uint16(NAN) == 0xFFFF and to_uint8(NAN) == 0xFF
    assert to_int16(NAN) == -1 and to_int8(NAN) == -1
    assert to_uint16(70000.0) == 70000 - 65536
    assert to_uint8(300.9) == 44 and to_uint8(-1.0) == 0xFF
    assert to_int16(40000.0) == 40000 - 65536 and to_int8(200.0) == -56
    assert to_uint8(3e9) == 3000000000 & 0xFF  # via UTRUNC.S, not the saturated TRUNC.S


@pytest.mark.parametrize("x, want", [
    (NAN, INT32_MAX), (NEG_NAN, INT32_MAX), (INF, INT32_MAX), (-INF, INT32_MIN),
    (0.0, 0), (-0.0, 0), (0.49999997, 0), (0.5, 1), (-0.5, -1), (1.5, 2), (2.5, 3),
    (-2.5, -3), (4095.0 * f32(0.5), 2048), (8388607.5, 8388608), (16777215.0, 16777215),
    (2147483520.0, 2147483520), (2147483648.0, INT32_MAX), (-2147483648.0, INT32_MIN),
    (1e39, INT32_MAX),  # rounds to +inf in binary32
])
def test_lroundf_examples(x, want):
    assert lroundf(x) == want


@FAST
@given(floats32)
def test_lroundf_is_half_away_from_zero_on_the_binary32_value(x):
    got = lroundf(x)
    if math.isnan(x) or abs(x) >= 2.0 ** 31:
        assert got == to_int32(x)
        return
    exact = Fraction(f32(x))
    want = math.floor(abs(exact) + Fraction(1, 2))
    assert got == (-want if exact < 0 else want)


@FAST
@given(st.floats(allow_nan=True, allow_infinity=True))
def test_casts_never_raise_and_stay_in_range(x):
    assert INT32_MIN <= to_int32(x) <= INT32_MAX
    assert 0 <= to_uint32(x) <= UINT32_MAX
    assert 0 <= to_uint16(x) <= 0xFFFF and 0 <= to_uint8(x) <= 0xFF
    assert -0x8000 <= to_int16(x) < 0x8000 and -0x80 <= to_int8(x) < 0x80
    assert INT32_MIN <= lroundf(x) <= INT32_MAX
    if math.isfinite(x) and abs(x) < 2.0 ** 31:
        assert to_int32(x) == math.trunc(x)


def test_lroundf_takes_a_float_not_a_double():
    # 2.4999999 is 2.5 in binary32: lroundf sees 2.5 and gives 3
    assert struct.unpack("<f", struct.pack("<f", 2.4999999))[0] == 2.5
    assert lroundf(2.4999999) == 3


def test_constrain_passes_nan_through():
    assert math.isnan(constrain(NAN, 0.0, 1.0))
    assert constrain(-INF, 0.0, 1.0) == 0.0 and constrain(INF, 0.0, 1.0) == 1.0
    assert constrain(0.3, 0.0, 1.0) == 0.3
    assert constrain(0.5, NAN, 1.0) == 0.5  # both comparisons false


def test_min_max_follow_the_comparison_order():
    assert math.isnan(c_min(NAN, 1.0)) and c_min(1.0, NAN) == 1.0
    assert math.isnan(c_max(NAN, 1.0)) and c_max(1.0, NAN) == 1.0
    assert c_min(2.0, 1.0) == 1.0 and c_max(2.0, 1.0) == 2.0
    assert fminf(NAN, 1.0) == 1.0 and fminf(1.0, NAN) == 1.0
    assert fmaxf(NAN, 1.0) == 1.0 and fmaxf(1.0, NAN) == 1.0
    assert math.isnan(fminf(NAN, NAN)) and fmaxf(-1.0, 2.0) == 2.0 and fminf(-1.0, 2.0) == -1.0
