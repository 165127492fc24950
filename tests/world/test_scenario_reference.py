"""world/default_scenario.toml is the format reference: every schema key with its range."""

from __future__ import annotations

import math
import re
from importlib import resources

import pytest

from world.scenario import MAX_ENTRIES, SCHEMA, Field

REFERENCE = resources.files("world").joinpath("default_scenario.toml").read_text(encoding="utf-8")
_HEADER = re.compile(r"^#?\s*\[\[?([A-Za-z_.]+)\]\]?")


def _sections(text: str) -> dict[str, list[str]]:
    """Lines of each table, headers written or commented out ("" = before the first header)."""
    out: dict[str, list[str]] = {"": []}
    current = ""
    for line in text.splitlines():
        m = _HEADER.match(line)
        if m:
            current = m.group(1)
            out.setdefault(current, [])
            continue
        out[current].append(line)
    return out


SECTIONS = _sections(REFERENCE)
FIELDS = [(table, f) for table, fields in SCHEMA.items() for f in fields]


def _line_of(table: str, f: Field) -> str | None:
    """The reference line that shows key `f` of `table` (as `key =` or in a `#   key` list)."""
    pattern = re.compile(rf"^#?\s*{re.escape(f.name)}(\s*=|\s{{2,}})")
    return next((line for line in SECTIONS.get(table, []) if pattern.match(line)), None)


@pytest.mark.parametrize("table, f", FIELDS, ids=[f"{t or 'top'}.{f.name}" for t, f in FIELDS])
def test_reference_shows_every_key_with_its_range(table: str, f: Field) -> None:
    line = _line_of(table, f)
    assert line is not None, f"default_scenario.toml does not show [{table}] {f.name}"
    if f.numeric:
        assert f.range_text() in line, f"[{table}] {f.name}: the line should say {f.range_text()}"
    for choice in f.choices:
        assert choice in line, f"[{table}] {f.name}: the line should name {choice!r}"


def test_reference_shows_every_table_and_array() -> None:
    assert set(SCHEMA) <= set(SECTIONS)


@pytest.mark.parametrize("array", sorted(MAX_ENTRIES))
def test_reference_states_each_arrays_bound(array: str) -> None:
    header = next(i for i, line in enumerate(REFERENCE.splitlines())
                  if (m := _HEADER.match(line)) and m.group(1) == array)
    near = "\n".join(REFERENCE.splitlines()[header:header + 3])
    assert f"at most {MAX_ENTRIES[array]} entries" in near


@pytest.mark.parametrize("table, f", FIELDS, ids=[f"{t or 'top'}.{f.name}" for t, f in FIELDS])
def test_every_numeric_key_has_a_finite_range(table: str, f: Field) -> None:
    if not f.numeric or f.kind == "dir":
        return
    lo = f.ge if f.ge is not None else f.gt
    hi = f.le if f.le is not None else f.lt
    assert lo is not None and hi is not None, f"[{table}] {f.name} needs both limits"
    assert math.isfinite(lo) and math.isfinite(hi) and lo < hi
    if f.default not in (None,) and isinstance(f.default, int | float):
        assert (f.ge is None or f.default >= f.ge) and (f.gt is None or f.default > f.gt)
        assert (f.le is None or f.default <= f.le) and (f.lt is None or f.default < f.lt)
