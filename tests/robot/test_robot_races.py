"""The robot's races, classified (issue 16): on the default scenario every race-detector
finding of the faithful build is one the spec names (a KNOWN_FINDINGS hazard), and with every
fix option on there is none (but of a known hazard that has no fix option, should one be added
without: none has today)."""

from __future__ import annotations

import pytest

from emu.detectors.base import accepted
from robot.assembly import build_robot
from robot.robot_explore import KNOWN_FINDINGS, known_accepts, robot_detectors
from services.fixes import FirmwareFixes

RACE_KINDS = ("race", "lockset", "atomicity")


def race_findings(fixes: FirmwareFixes) -> list:
    r = build_robot(fixes=fixes, monitors=[robot_detectors(stop="never")])
    try:
        r.run(until_ms=r.scenario.duration_ms)
        assert r.kernel.now_ns == r.scenario.duration_ms * 1_000_000
        return [f for f in r.kernel.findings if f.kind in RACE_KINDS]
    finally:
        r.close()


def _named(f, known) -> list[str]:
    return [k.name for k in known if accepted(f, k.rules)]


@pytest.fixture(scope="module")
def faithful() -> list:
    return race_findings(FirmwareFixes())


def test_every_race_of_the_faithful_build_names_a_hazard(faithful):
    assert faithful, "the faithful robot has races (H5, H7, H8, H15, ...)"
    unnamed = [str(f).splitlines()[0] for f in faithful if not _named(f, KNOWN_FINDINGS)]
    assert not unnamed, unnamed
    names = {n for f in faithful for n in _named(f, KNOWN_FINDINGS)}
    # H12 and H13 need odom's periodic loop, which the faithful build reaches at ~17.5 s
    assert {"H5", "H7", "H8", "H12", "H13", "H15", "H17"} <= names


def test_every_fix_on_leaves_no_race_but_of_hazards_without_a_fix():
    found = race_findings(FirmwareFixes.all())
    no_fix = [k for k in known_accepts(FirmwareFixes.names()) if k.fix is None]
    left = [str(f).splitlines()[0] for f in found if not _named(f, no_fix)]
    assert not left, left
    assert not no_fix  # every known hazard has its fix option
