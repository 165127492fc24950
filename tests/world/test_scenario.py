"""Scenario files: the default scenario, loading, line lookup and validation errors."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from world import ScenarioError, default_scenario, load_scenario, parse_scenario
from world.scenario import ControlCommand, TextCommand, VectorCommand
from world.toml_lines import key_lines, line_of


def test_default_scenario_content() -> None:
    s = default_scenario()
    assert s.name == "default"
    assert (s.arena.width_mm, s.arena.height_mm, s.arena.layout) == (555.0, 355.0, "firmware")
    assert 20_000 <= s.duration_ms <= 30_000
    # it drives on after the faithful build's IMU is ready (~17.5 s), so the yaw is the gyro's
    assert max(e.t_ns for e in s.timeline if not isinstance(e.command, TextCommand)) > 18e9
    kinds = [e.command for e in s.timeline]
    assert any(isinstance(c, VectorCommand) and c.long > 0 for c in kinds)  # forward
    assert any(isinstance(c, ControlCommand) and c.dir in (5, 6) for c in kinds)  # turns
    assert any(isinstance(c, ControlCommand) and c.dir in (3, 4) for c in kinds)  # strafes
    assert any(isinstance(c, TextCommand) for c in kinds)
    assert [e.t_ns for e in s.timeline] == sorted(e.t_ns for e in s.timeline)


def test_scenarios_are_frozen() -> None:
    s = default_scenario()
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.seed = 2  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.arena.width_mm = 1.0  # type: ignore[misc]


def test_load_from_file(tmp_path: Path) -> None:
    path = tmp_path / "walk.toml"
    path.write_text("""
seed = 7
duration_ms = 3000
[[obstacles]]
kind = "cylinder"
x_mm = 400.0
y_mm = 100.0
radius_mm = 20.0
[[timeline]]
t_ms = 100
cmd = "control"
dir = 4
speed = 0.5
[[faults]]
t_ms = 200
device = "vl53l5cx"
kind = "data_nack"
count = 3
""")
    s = load_scenario(path)
    assert (s.name, s.seed, s.duration_ns) == ("walk", 7, 3_000_000_000)
    assert s.obstacles[0].kind == "cylinder" and s.obstacles[0].radius_mm == 20.0
    assert s.timeline[0].command == ControlCommand(4, 0.5)
    assert s.timeline[0].t_ns == 100_000_000
    assert (s.faults[0].device, s.faults[0].kind, s.faults[0].count) == ("vl53l5cx",
                                                                         "data_nack", 3)
    assert s.source == str(path)


def test_key_lines_maps_tables_arrays_and_keys() -> None:
    text = """# comment
seed = 3
[arena]
width_mm = 10
[[arena.tags]]
id = 1
[[arena.tags]]
id = 2
[[timeline]]
t_ms = 0
note = '''
multi = 1
'''
cmd = "text"
[[timeline]]
"quoted key" = [1,
  2]
cmd = "vector"
"""
    lines = key_lines(text)
    assert lines[("seed",)] == 2
    assert lines[("arena", "width_mm")] == 4
    assert lines[("arena", "tags", 1, "id")] == 8
    assert lines[("timeline", 0, "cmd")] == 14
    assert ("multi",) not in lines and ("timeline", 0, "multi") not in lines
    assert lines[("timeline", 1, "quoted key")] == 16
    assert lines[("timeline", 1, "cmd")] == 18
    assert line_of(lines, ("timeline", 1, "speed")) == 15  # falls back to the table header


BASE = 'duration_ms = 5000\n'


@pytest.mark.parametrize(("text", "key", "value", "line"), [
    (BASE + "[arena]\nwidth_mm = -5.0\n", "arena.width_mm", -5.0, 3),
    (BASE + "[arena]\nwidht_mm = 500.0\n", "arena.widht_mm", 500.0, 3),
    (BASE + '[arena]\nlayout = "square"\n', "arena.layout", "square", 3),
    (BASE + '[drive]\nvariation = "yes"\n', "drive.variation", "yes", 3),
    (BASE + "[drive]\ngain_min = 1.5\n", "drive.gain_min", 1.5, 3),
    (BASE + "[drive]\ngains = [1.0, 1.0, 1.0]\n", "drive.gains", [1.0, 1.0, 1.0], 3),
    (BASE + "[robot]\nx_mm = 10.0\n", "robot.x_mm", 10.0, 3),
    (BASE + "[physics]\nstep_ms = 0.0\n", "physics.step_ms", 0.0, 3),
    (BASE + '[[timeline]]\nt_ms = 10\ncmd = "jump"\n', "timeline[0].cmd", "jump", 4),
    (BASE + '[[timeline]]\nt_ms = 10\ncmd = "vector"\nlong = 1.5\n', "timeline[0].long", 1.5,
     5),
    (BASE + '[[timeline]]\nt_ms = 10\ncmd = "control"\ndir = "Sideways"\nspeed = 1\n',
     "timeline[0].dir", "Sideways", 5),
    (BASE + '[[timeline]]\nt_ms = 10\ncmd = "control"\ndir = 999\nspeed = 1\n',
     "timeline[0].dir", 999, 5),
    (BASE + '[[timeline]]\nt_ms = 10\ncmd = "vector"\ntext = "hi"\n', "timeline[0].text",
     "hi", 5),
    (BASE + '[[timeline]]\nt_ms = 10\ncmd = "text"\n\n[[timeline]]\nt_ms = 5\ncmd = "vector"\n',
     "timeline[0].text", None, 2),
    (BASE + '[[timeline]]\nt_ms = 10\ncmd = "vector"\n[[timeline]]\nt_ms = 5\ncmd = "vector"\n',
     "timeline[1].t_ms", 5.0, 6),
    (BASE + '[[timeline]]\nt_ms = 9000\ncmd = "vector"\n', "timeline[0].t_ms", 9000.0, 3),
    (BASE + '[[faults]]\nt_ms = 1\ndevice = "gpu"\nkind = "timeout"\n', "faults[0].device",
     "gpu", 4),
    (BASE + '[[faults]]\nt_ms = 1\ndevice = "bus"\nkind = "melt"\n', "faults[0].kind", "melt",
     5),
    (BASE + '[[faults]]\nt_ms = 1\ndevice = "bus"\nkind = "timeout"\nprobability = 2.0\n',
     "faults[0].probability", 2.0, 6),
    (BASE + '[[faults]]\nt_ms = 1\ndevice = "bus"\nkind = "timeout"\ncount = 0\n',
     "faults[0].count", 0, 6),
    (BASE + '[[obstacles]]\nkind = "box"\nx_mm = 1\ny_mm = 2\nwidth_mm = 3\n',
     "obstacles[0].depth_mm", None, 2),
    (BASE + '[[obstacles]]\nkind = "cylinder"\nx_mm = 1\ny_mm = 2\nradius_mm = 3\n'
     'width_mm = 4\n', "obstacles[0].width_mm", 4, 7),
    (BASE + "[[tags]]\nid = 40\nx_mm = 1\ny_mm = 2\nface_deg = 0\n", "tags[0].id", 40, 3),
    (BASE + "[arena]\n[[arena.tags]]\nid = 3\nz_mm = -1.0\n", "arena.tags[0].z_mm", -1.0, 5),
    (BASE + "seed = -1\n", "seed", -1, 2),
    (BASE + "seed = 1.5\n", "seed", 1.5, 2),
    (BASE + "[tof]\nfov_deg = 120\n", "tof.fov_deg", 120, 3),
    (BASE + "[camera]\ntag_white = 300\n", "camera.tag_white", 300, 3),
    (BASE + "tof = 3\n", "tof", 3, 2),
])
def test_validation_error_names_key_value_and_line(text: str, key: str, value: object,
                                                   line: int) -> None:
    with pytest.raises(ScenarioError) as info:
        parse_scenario(text, "bad")
    err = info.value
    assert (err.key, err.line) == (key, line), str(err)
    assert err.value == value
    message = str(err)
    assert message.startswith(f"bad:{line}: {key} = ")
    assert (repr(value) if value is not None else "<missing>") in message


def test_syntax_error_reports_line() -> None:
    with pytest.raises(ScenarioError) as info:
        parse_scenario("seed = 1\n[arena]\nwidth_mm = = 3\n", "broken")
    assert info.value.line == 3
    assert "broken:3:" in str(info.value) and "width_mm = = 3" in str(info.value)


def test_control_names_are_case_insensitive_and_stop_needs_no_speed() -> None:
    s = parse_scenario(BASE + '[[timeline]]\nt_ms = 1\ncmd = "control"\ndir = "strafel"\n'
                       'speed = 0.3\n[[timeline]]\nt_ms = 2\ncmd = "control"\ndir = "Stop"\n')
    assert [e.command for e in s.timeline] == [ControlCommand(3, 0.3), ControlCommand(0, 0.0)]
