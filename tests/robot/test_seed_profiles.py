"""Firmware build profiles: seed and shipped, chosen by option, scenario key or default."""

from __future__ import annotations

from dataclasses import replace

import pytest

from robot.assembly import build_robot
from robot.cli import main
from services.profiles import DEFAULT_PROFILE, PROFILES, profile_of
from world.scenario import ScenarioError, default_scenario, parse_scenario


def test_profiles_table_and_errors():
    assert set(PROFILES) == {"seed", "shipped", "seed-udp"}
    assert PROFILES["seed-udp"].legacy_udp and not PROFILES["seed"].legacy_udp
    shipped = PROFILES["shipped"]
    assert not (shipped.pose_service or shipped.lidar_projector or shipped.occupancy_map)
    seed = PROFILES["seed"]
    assert seed.pose_service and seed.lidar_projector and seed.occupancy_map
    assert profile_of(None).name == DEFAULT_PROFILE
    with pytest.raises(ValueError,
                       match="unknown firmware profile 'x'; known: seed, shipped, seed-udp"):
        profile_of("x")


def test_scenario_key_selects_and_option_overrides():
    sc = parse_scenario('name = "p"\nduration_ms = 100\nprofile = "shipped"\n')
    assert sc.profile == "shipped"
    r = build_robot(sc)
    try:
        assert r.profile == "shipped" and r.app.profile == "shipped"
    finally:
        r.close()
    r = build_robot(replace(default_scenario(), profile="shipped"), profile="seed")
    try:
        assert r.profile == "seed"
    finally:
        r.close()
    with pytest.raises(ScenarioError, match="must be one of seed, shipped, seed-udp"):
        parse_scenario('name = "p"\nprofile = "lab"\n')


@pytest.mark.parametrize("name", ["seed", "shipped"])
def test_cli_summary_names_the_profile(capsys, name):
    code = main(["run", "--quiet", "--duration-ms", "300", "--profile", name])
    out, _ = capsys.readouterr()
    assert code == 0
    assert f"profile: {name} (" in out


def test_cli_rejects_an_unknown_profile(capsys):
    code = main(["run", "--quiet", "--duration-ms", "100", "--profile", "lab"])
    _, err = capsys.readouterr()
    assert code == 2 and "unknown --profile 'lab'; known: seed, shipped" in err
