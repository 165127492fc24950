"""Fuzzed config files: parsing never raises and every field keeps its C type (issue 20 §1, §6).

The firmware has no range checks: whatever the text, the loader stores a bool, a uint32, a uint8,
a binary32 float (NaN and inf included) or a string, and the run goes on (tests/robot/
test_bad_floats.py runs the firmware on such values).
"""

from __future__ import annotations

import math

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from services.config.app_config import SECTIONS, AppConfig, ValueType
from services.config.c_numbers import f32
from services.config.config_service import parse_config_bytes

KEYS = [(section, spec) for section in SECTIONS for spec in section.keys]
VALUES = st.one_of(
    st.sampled_from(["nan", "-nan", "inf", "-infinity", "NaN(123)", "1e39", "-1e-50", "9" * 500,
                     "-" + "9" * 500, "-2147483648", "4294967296", "0x10", " 12 ", "1,5", "",
                     "true", "yes", "\x00", "\t", "é", "=", "#", "1e", "."]),
    st.text(alphabet="0123456789+-.eEinfaINFA xX#=\t", max_size=30),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-(2**80), 2**80).map(str),
)


def _line(data: st.DataObject) -> bytes:
    section, spec = data.draw(st.sampled_from(KEYS))
    raw = f"{spec.key}={data.draw(VALUES)}".encode("utf-8", "surrogatepass")
    return raw + data.draw(st.sampled_from([b"\n", b"\r\n", b"", b"\n\n"]))


def _check(section, data: bytes) -> None:
    cfg = AppConfig()
    target = getattr(cfg, section.attr)
    parse_config_bytes(data, section, target)
    for spec in section.keys:
        v = getattr(target, spec.field)
        if spec.type is ValueType.BOOL:
            assert isinstance(v, bool)
        elif spec.type is ValueType.U32:
            assert isinstance(v, int) and 0 <= v <= 0xFFFFFFFF
        elif spec.type is ValueType.U8:
            assert isinstance(v, int) and 0 <= v <= 0xFF
        elif spec.type is ValueType.F32:
            assert isinstance(v, float) and (math.isnan(v) or f32(v) == v)
        else:
            assert isinstance(v, str)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_fuzzed_key_value_files_parse_to_typed_fields(data):
    section = data.draw(st.sampled_from(SECTIONS))
    body = b"".join(_line(data) for _ in range(data.draw(st.integers(0, 12))))
    if data.draw(st.booleans()):
        at = data.draw(st.integers(0, len(body)))
        body = body[:at] + data.draw(st.binary(max_size=8)) + body[at:]
    _check(section, body)


@settings(max_examples=60, deadline=None)
@given(st.sampled_from(SECTIONS), st.binary(max_size=300))
def test_random_bytes_parse_to_typed_fields(section, body):
    _check(section, body)
