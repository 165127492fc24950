"""Edited and damaged replay files: a clear error naming the field, never a traceback or a hang.

Issue 20 §5: a replay file is validated against its schema before anything runs, and a replay
whose event hash differs from the saved one is not "reproduced".
"""

from __future__ import annotations

import copy
import json
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from emu.explore import REPLAY_FORMAT, REPLAY_VERSION, Replay, explore
from emu.replay_file import ReplayFileError, check_replay
from robot.cli import main
from tests.races.zoo.lost_update import buggy

PROGRAM = "tests.races.zoo.lost_update:buggy"


@pytest.fixture(scope="module")
def good() -> dict:
    res = explore(buggy, runs=20, until_ms=16, program=PROGRAM)
    assert res.failed and res.replay is not None
    d = res.replay.to_json()
    d["root"] = str(Path(__file__).resolve().parents[2])
    return d


def _edit(d: dict, path: tuple, value) -> dict:
    out = copy.deepcopy(d)
    target = out
    for key in path[:-1]:
        target = target[key]
    if value is _DELETE:
        del target[path[-1]]
    else:
        target[path[-1]] = value
    return out


_DELETE = object()
EDITS = [
    ((), None, ""), ((), [], ""),
    (("log",), None, "log"), (("log",), [[0, "hold"]], "log[0]"), (("log",), [["0", "x", 1]],
                                                                    "log[0]"),
    (("log",), [[-1, "hold", 1]], "log[0]"), (("log",), _DELETE, "log"),
    (("program",), 5, "program"), (("program",), "", "program"),
    (("until_ms",), "16", "until_ms"), (("until_ms",), None, "until_ms"),
    (("until_ms",), 1e300, "until_ms"), (("until_ms",), -1, "until_ms"),
    (("until_ms",), True, "until_ms"),
    (("detectors",), "all", "detectors"), (("detectors", "detectors"), [], "detectors.detectors"),
    (("detectors", "detectors", "nope"), {}, "detectors.detectors"),
    (("detectors", "detectors", "race"), {"bogus_option": 1}, "detectors"),
    (("detectors", "stop"), "sometimes", "detectors.stop"),
    (("accept",), "race", "accept"), (("accept",), [{"kind": 1}], "accept[0]"),
    (("accept",), [{"colour": "red"}], "accept[0]"),
    (("finding",), "race", "finding"), (("finding",), {}, "finding.kind"),
    (("finding", "tasks"), "rx", "finding.tasks"), (("finding", "time_ns"), "3",
                                                    "finding.time_ns"),
    (("finding", "severity"), "fatal", "finding.severity"),
    (("version",), 0, "version"), (("version",), -1, "version"), (("version",), 99, "version"),
    (("version",), "1", "version"), (("format",), "other", "format"),
    (("seed",), -1, "seed"), (("seed",), 1.5, "seed"), (("max_delay_us",), -5, "max_delay_us"),
    (("fail_on",), "never", "fail_on"), (("check",), 3, "check"), (("event_hash",), 7,
                                                                   "event_hash"),
    (("runs",), "many", "runs"),
]


@pytest.mark.parametrize("path, value, field", EDITS,
                         ids=[f"{'.'.join(map(str, p)) or 'top'}={v!r}"[:60] for p, v, _ in EDITS])
def test_bad_field_is_a_replay_file_error_naming_it(good, path, value, field):
    d = value if path == () else _edit(good, path, value)
    with pytest.raises(ReplayFileError) as info:
        Replay.from_json(d)
    assert info.value.field == field, str(info.value)


def test_the_good_file_passes_and_reproduces(good):
    run = Replay.from_json(good).run()
    assert run.ok and "reproduced exactly" in str(run)


def _cli(tmp_path: Path, d, capsys) -> tuple[int, str, str]:
    path = tmp_path / "r.json"
    path.write_text(d if isinstance(d, str) else json.dumps(d))
    code = main(["replay", str(path)])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize("text", ["", "{", "[" * 100_000 + "]" * 100_000, "null", "[]",
                                  '{"format": "bugbot-replay"}'])
def test_cli_reports_damaged_files(tmp_path, capsys, text):
    code, _, err = _cli(tmp_path, text, capsys)
    assert code == 2 and err.startswith("bugbot-emu: error:") and "Traceback" not in err


def test_cli_reports_a_non_utf8_file(tmp_path, capsys):
    path = tmp_path / "r.json"
    path.write_bytes(b'{"format": "bugbot-replay\xff"}')
    assert main(["replay", str(path)]) == 2
    assert "UTF-8" in capsys.readouterr().err


def test_cli_null_program_needs_an_override(tmp_path, capsys, good):
    code, _, err = _cli(tmp_path, _edit(good, ("program",), None), capsys)
    assert code == 2 and "names no program" in err


def test_an_edited_event_hash_is_not_reproduced(tmp_path, capsys, good):
    code, out, _ = _cli(tmp_path, _edit(good, ("event_hash",), "0123456789abcdef-1"), capsys)
    assert code == 3 and "NOT reproduced: same failure, different event hash" in out
    code, out, _ = _cli(tmp_path, good, capsys)
    assert code == 0 and "reproduced exactly" in out


JSONISH = st.recursive(st.none() | st.booleans() | st.integers(-2**40, 2**40) |
                       st.floats(allow_nan=False) | st.text(max_size=8),
                       lambda inner: st.lists(inner, max_size=3) |
                       st.dictionaries(st.text(max_size=6), inner, max_size=3), max_leaves=8)


def _fuzz_fields(good: dict, data: st.DataObject) -> None:
    d = copy.deepcopy(good)
    for _ in range(data.draw(st.integers(1, 3))):
        key = data.draw(st.sampled_from(sorted(d) + ["extra"]))
        d[key] = data.draw(JSONISH)
    try:
        check_replay(d, REPLAY_FORMAT, REPLAY_VERSION)
    except ReplayFileError as e:
        assert e.field is not None and str(e)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_fuzz_fields_give_replay_file_errors_only(good, data):
    _fuzz_fields(good, data)


@pytest.mark.slow
@settings(max_examples=5000, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_fuzz_fields_give_replay_file_errors_only_in_depth(good, data):
    _fuzz_fields(good, data)


@pytest.mark.parametrize("data", [b"[" * 100_000 + b"]" * 100_000, b'{"target": "robot"\xff}',
                                  b'{"target": "robot", '])
def test_robot_replay_loading_names_the_damage(tmp_path, data):
    from robot.robot_explore import RobotReplay, load_replay
    path = tmp_path / "r.json"
    path.write_bytes(data)
    for load in (load_replay, RobotReplay.load):
        with pytest.raises(ReplayFileError):
            load(path)
