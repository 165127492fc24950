"""C `atol` with the ESP32's 32-bit long: saturation to LONG_MAX and LONG_MIN (issue 20 §6)."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from services.config.app_config import MOTION, SYSTEM
from services.config.c_numbers import scan_long
from services.config.config_values import convert

LONG_MIN, LONG_MAX = -(2**31), 2**31 - 1


@pytest.mark.parametrize("text, value, overflow", [
    ("-2147483648", LONG_MIN, False), ("-2147483649", LONG_MIN, True),
    ("2147483647", LONG_MAX, False), ("2147483648", LONG_MAX, True),
    ("-" + "9" * 500, LONG_MIN, True), ("9" * 500, LONG_MAX, True),
    ("-000000000002147483648", LONG_MIN, False), ("+7", 7, False), (" \t-12abc", -12, False),
    ("-", 0, False), ("", 0, False), ("abc", 0, False),
])
def test_atol_saturates_like_newlib(text, value, overflow):
    scan = scan_long(text)
    assert (scan.value, scan.overflow) == (value, overflow)


@settings(max_examples=500, deadline=None)
@given(st.sampled_from(["", "+", "-"]), st.text(alphabet="0123456789", min_size=1, max_size=40),
       st.sampled_from(["", "x", " 5", ".5"]))
def test_atol_is_the_clamped_decimal_value(sign, digits, tail):
    want = max(LONG_MIN, min(LONG_MAX, int(sign + digits)))
    assert scan_long(sign + digits + tail).value == want


def test_uint32_keys_store_the_wrapped_long():
    rate = MOTION.key("control_rate_hz")
    assert rate is not None
    assert convert(rate, "-2147483648").value == 2147483648  # LONG_MIN as uint32
    assert convert(rate, "-2147483649").value == 2147483648  # saturated first
    assert convert(rate, "99999999999").value == 2147483647
    delay = SYSTEM.key("boot_delay_ms")
    assert delay is not None and convert(delay, "-1").value == 0xFFFFFFFF
