"""Bad scenario files: every one is a ScenarioError naming the key, the value and the line."""

from __future__ import annotations

import re
from importlib import resources
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from world.scenario import MAX_ENTRIES, SCHEMA, ScenarioError, load_scenario, parse_scenario

REFERENCE = resources.files("world").joinpath("default_scenario.toml").read_text(encoding="utf-8")


def _error(text: str) -> ScenarioError:
    with pytest.raises(ScenarioError) as info:
        parse_scenario(text, "bad")
    return info.value


@pytest.mark.parametrize("text, key, line, says", [
    ("[drive]\ncontrol_step_ms = 1e-9\n", "drive.control_step_ms", 2, "[0.1, 1000]"),
    ("[tof]\nsigma_rel = 1e300\n", "tof.sigma_rel", 2, "[0, 1]"),
    ("[drive]\ngains = [inf, 1.0, 1.0, 1.0]\n", "drive.gains", 2, "finite"),
    ("[drive]\ngains = [1.0, nan, 1.0, 1.0]\n", "drive.gains", 2, "finite"),
    ("[drive]\ncross_terms = [0, 0, 0, 2]\n", "drive.cross_terms", 2, "[-1, 1]"),
    ("[drive]\nlinear_speed_mm_s = 1e9\n", "drive.linear_speed_mm_s", 2, "[0, 5000]"),
    ("[drive]\nyaw_rate_rad_s = inf\n", "drive.yaw_rate_rad_s", 2, "finite"),
    ("\n\n[tof]\nmax_range_mm = 2000.0\nmin_range_mm = 3000.0\n", "tof.min_range_mm", 5,
     "< max_range_mm"),
    ("[tof]\ncorner_max_range_mm = 10.0\n", "tof.min_range_mm", 1, "< corner_max_range_mm"),
    ("duration_ms = 1e300\n", "duration_ms", 1, "(0, 3600000]"),
    ("duration_ms = nan\n", "duration_ms", 1, "finite"),
    ("[physics]\nstep_ms = 0.000001\n", "physics.step_ms", 2, "[0.1, 20]"),
    ("seed = " + "9" * 400 + "\n", "seed", 1, "[0, 4294967295]"),
    ("[camera]\ngain = " + "9" * 400 + "\n", "camera.gain", 2, "(0, 100]"),
    ("[camera]\nsupersample = 64\n", "camera.supersample", 2, "[1, 8]"),
    ("[drive]\ngain_min = 2.0\n", "drive.gain_min", 2, "gain_max"),
    ("[[obstacles]]\nkind = 'box'\nx_mm = 1e9\ny_mm = 0\nwidth_mm = 1\ndepth_mm = 1\n",
     "obstacles[0].x_mm", 3, "[-100000, 100000]"),
    ("[[faults]]\nt_ms = 0\ndevice = 'bus'\nkind = 'power_loss'\n", "faults[0].device", 3,
     "needs a device"),
    ("[[faults]]\nt_ms = 0\ndevice = 'pca9685'\nkind = 'corrupt'\nprobability = 1.5\n",
     "faults[0].probability", 5, "[0, 1]"),
    ("[[timeline]]\nt_ms = 0\ncmd = 'text'\ntext = '" + "x" * 70000 + "'\n", "timeline[0].text",
     4, "65536"),
    ("[[timeline]]\nt_ms = 0\ncmd = 'vector'\nrot = nan\n", "timeline[0].rot", 4, "finite"),
])
def test_bad_value_names_key_value_and_line(text: str, key: str, line: int, says: str) -> None:
    e = _error(text)
    assert (e.key, e.line) == (key, line), str(e)
    assert says in str(e) and f"bad:{line}: {key} = " in str(e)


def test_deep_nesting_is_an_error_on_its_line_not_a_recursion_error() -> None:
    for text in ("\n[drive]\ngains = " + "[" * 5000 + "]" * 5000 + "\n",
                 "\n[drive]\ngains = " + "{a=" * 5000 + "1" + "}" * 5000 + "\n",
                 "\n[drive]\ngains = [\n" + "[" * 3000 + "\n" + "]" * 3001 + "\n"):
        e = _error(text)
        assert e.line in (3, 4) and "nested" in str(e)


def test_deep_brackets_inside_strings_are_fine() -> None:
    s = parse_scenario("[[timeline]]\nt_ms = 0\ncmd = 'text'\ntext = '" + "[" * 100 + "'\n")
    assert s.timeline[0].command.text == "[" * 100  # type: ignore[union-attr]


@pytest.mark.parametrize("array", sorted(MAX_ENTRIES))
def test_arrays_of_tables_are_bounded(array: str) -> None:
    most = MAX_ENTRIES[array]
    entry = {"obstacles": "kind = 'cylinder'\nx_mm = 1\ny_mm = 1\nradius_mm = 1\n",
             "tags": "id = 1\nx_mm = 1\ny_mm = 1\nface_deg = 0\n", "arena.tags": "id = 1\n",
             "timeline": "t_ms = 0\ncmd = 'vector'\n",
             "faults": "t_ms = 0\ndevice = 'bmi270'\nkind = 'timeout'\n"}[array]
    text = "".join(f"[[{array}]]\n{entry}" for _ in range(most + 1))
    e = _error(text)
    assert e.key == array and f"at most {most}" in str(e)
    assert e.line == 1 + most * (1 + entry.count("\n"))  # the first entry too many
    parse_scenario("".join(f"[[{array}]]\n{entry}" for _ in range(min(most, 50))))


def test_a_million_obstacles_fail_before_tomllib_parses_them(monkeypatch) -> None:
    import world.scenario as S
    monkeypatch.setattr(S.tomllib, "loads", lambda text: pytest.fail("tomllib was called"))
    text = "[[obstacles]]\nkind = 'box'\n" * 1_000_000
    e = _error(text)
    assert e.key == "obstacles" and e.line == 2 * MAX_ENTRIES["obstacles"] + 1


def test_non_utf8_file_names_the_line_and_byte(tmp_path: Path) -> None:
    path = tmp_path / "latin1.toml"
    path.write_bytes(b"seed = 1\n\nname = 'caf\xe9'\n")
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert info.value.line == 3 and "UTF-8" in str(info.value) and "e9" in str(info.value)


def test_unreadable_or_huge_file_is_a_scenario_error(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenario(tmp_path / "missing.toml")
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenario(tmp_path)
    big = tmp_path / "big.toml"
    with big.open("wb") as f:
        f.truncate(9 * 1024 * 1024)
    with pytest.raises(ScenarioError, match="at most"):
        load_scenario(big)


def test_long_values_are_cut_in_the_message() -> None:
    e = _error("[arena]\nlayout = '" + "x" * 10_000 + "'\n")
    assert len(str(e)) < 400 and e.key == "arena.layout" and e.line == 2


# ---------------------------------------------------------------- fuzz: mutated reference files

NUMERIC_LINES = [i for i, line in enumerate(REFERENCE.splitlines())
                 if re.match(r"^[a-z_]+ = [-0-9.]", line)]
BAD_VALUES = st.one_of(
    st.sampled_from(["nan", "inf", "-inf", "1e300", "-1e300", "1e-300", "0", "-1", "9" * 400,
                     "-" + "9" * 400, "true", "'x'", "[]", "[1, 2]", "{a = 1}", "0x7fffffff",
                     "2147483648", "1e9", "0.000001"]),
    st.floats(allow_nan=True, allow_infinity=True).map(lambda x: repr(x).replace("nan", "nan")),
    st.integers(min_value=-(2**70), max_value=2**70).map(str),
)


def _check(text: str) -> None:
    """Parsing gives a Scenario or a ScenarioError with a key or a line, nothing else."""
    try:
        parse_scenario(text, "fuzz")
    except ScenarioError as e:
        assert e.line is not None or "nested" in str(e) or "syntax" in str(e), str(e)
        assert str(e).startswith("fuzz:")


def _one_bad_number(index: int, value: str) -> None:
    lines = REFERENCE.splitlines()
    key = lines[index].split("=")[0].strip()
    lines[index] = f"{key} = {value}"
    _check("\n".join(lines))


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(NUMERIC_LINES), BAD_VALUES)
def test_fuzz_one_bad_number_in_the_reference(index: int, value: str) -> None:
    _one_bad_number(index, value)


@pytest.mark.slow
@settings(max_examples=3000, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(NUMERIC_LINES), BAD_VALUES)
def test_fuzz_one_bad_number_in_the_reference_in_depth(index: int, value: str) -> None:
    _one_bad_number(index, value)


def _byte_edits(data: st.DataObject) -> None:
    text = REFERENCE
    for _ in range(data.draw(st.integers(1, 4))):
        at = data.draw(st.integers(0, len(text)))
        edit = data.draw(st.sampled_from(["delete", "insert", "replace"]))
        piece = data.draw(st.text(alphabet="[]{}=\"'#\n ,.0123456789aenfitx-_", max_size=6))
        if edit == "delete":
            text = text[:at] + text[at + len(piece) + 1:]
        elif edit == "insert":
            text = text[:at] + piece + text[at:]
        else:
            text = text[:at] + piece + text[at + len(piece):]
    _check(text)


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_fuzz_byte_edits_of_the_reference(data: st.DataObject) -> None:
    _byte_edits(data)


@pytest.mark.slow
@settings(max_examples=3000, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_fuzz_byte_edits_of_the_reference_in_depth(data: st.DataObject) -> None:
    _byte_edits(data)


def test_schema_tables_all_have_a_fuzzable_line() -> None:
    tables_with_numbers = {t for t, fs in SCHEMA.items() if any(f.numeric for f in fs)}
    assert {"", "arena", "robot", "drive", "physics", "tof", "camera"} <= tables_with_numbers
    assert len(NUMERIC_LINES) > 40


def test_an_unknown_array_of_tables_is_reported_on_its_header_line() -> None:
    """A damaged [[timeline]] header ("[[imeline]]", found by the byte-edit fuzz) names its line."""
    lines = REFERENCE.splitlines()
    n = next(i for i, line in enumerate(lines) if line.strip() == "[[timeline]]")
    lines[n] = "[[imeline]]"
    with pytest.raises(ScenarioError) as e:
        parse_scenario("\n".join(lines), "fuzz")
    assert e.value.line == n + 1 and "imeline" in str(e.value) and "unknown key" in str(e.value)


def test_an_unknown_dotted_table_is_reported_on_its_header_line() -> None:
    lines = REFERENCE.splitlines()
    n = next(i for i, line in enumerate(lines) if line.strip() == "[[timeline]]")
    lines[n] = "[[t.imeline]]"
    with pytest.raises(ScenarioError) as e:
        parse_scenario("\n".join(lines), "fuzz")
    assert e.value.line == n + 1 and "unknown key" in str(e.value)
