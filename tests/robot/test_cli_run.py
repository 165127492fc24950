"""`bugbot-emu run`: the main job's summary, and clear errors with a non-zero exit."""

from __future__ import annotations

from pathlib import Path

import pytest

from robot.cli import main


def run_cli(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(["run", *argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_run_with_no_arguments_runs_the_default_scenario(capsys):
    code, out, err = run_cli(capsys)
    assert code == 0
    assert "scenario 'default', seed 1, 24000 ms virtual" in out
    assert "x real time" in out.splitlines()[0]
    for section in ("Boot log (highlights):", "Tasks (", "g_i2cMutex:", "Findings:",
                    "Pose at end:"):
        assert section in out
    assert "[BugBot] IP=192.168.4.1  UI: http://192.168.4.1/config" in out  # end of setup()
    assert "[LidarLib] begin ok" in out
    rows: dict[str, list[list[str]]] = {}
    for line in out.splitlines():
        if line.startswith("  ") and len(line.split()) == 11:
            rows.setdefault(line.split()[0], []).append(line.split())
    assert {"odom", "motion", "lidar", "net_tx", "loopTask", "async_tcp"} <= set(rows)
    assert int(rows["lidar"][0][9]) > 0  # the faithful lidar overruns its 33 ms period
    # the IMU calibrates late (H2: lidar's bring-up holds the bus), and the scenario runs past it
    assert [r[1].split("@")[0] for r in rows["odom"]] == ["init+calib", "periodic"]
    ready = float(rows["odom"][1][1].split("@")[1].rstrip("s"))
    assert 15.0 < ready < 20.0
    assert "IMU: ready at" in out
    assert "lidar" in out.split("longest hold:")[1].splitlines()[1]  # H2: lidar holds longest
    assert "virtual" in err  # the progress bar


def test_fix_options_and_duration(capsys):
    code, out, _ = run_cli(capsys, "--quiet", "--duration-ms", "2500", "--fix", "h2,h5",
                           "--seed", "4")
    assert code == 0
    assert "seed 4, 2500 ms virtual" in out and "firmware: fixes h2, h5" in out


@pytest.mark.parametrize("argv,text", [
    (("--duration-ms", "-5"), "--duration-ms must be positive"),
    (("--fix", "h99"), "unknown fix option 'h99'"),
    (("--scenario", "no/such/file.toml"), "scenario file not found: no/such/file.toml"),
    (("--seed", "-1"), "--seed must be >= 0"),
])
def test_bad_options_are_reported_with_exit_2(capsys, argv, text):
    code, _, err = run_cli(capsys, "--quiet", *argv)
    assert code == 2 and text in err


def test_bad_scenario_names_key_value_and_line(capsys, tmp_path: Path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\nduration_ms = 1000\n[robot]\nx_mm = "far"\ny_mm = 10.0\n')
    code, _, err = run_cli(capsys, "--quiet", "--scenario", str(bad))
    assert code == 2
    assert "robot.x_mm" in err and "'far'" in err and ":4:" in err


def test_fix_list(capsys):
    with pytest.raises(SystemExit) as e:
        main(["run", "--fix", "list"])
    out, _ = capsys.readouterr()
    assert e.value.code == 0
    for name in ("h2", "h3", "h4", "h5", "h12", "h13"):
        assert name in out
