"""The seed's thread-safety table, checked on the robot: one race test per row.

Each row's resource is explored on the default scenario and on a scenario (or rig) that
stresses it; a row is *verified* when no schedule shows a finding on it (and at least two
actors used it, so the check is not vacuous), *refuted* when one does: the refuting schedule's
replay file is committed in ``tests/races/replays/`` and replayed here as a regression test.
The default suite explores two short windows per target; the ``slow`` tests run the figures
the README states (40 schedules of 500 ms per target, ``-j 2``).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from robot.robot_explore import RobotReplay, explore_robot, robot_detectors
from tests.races.thread_safety import ROWS

REPLAYS = Path(__file__).resolve().parent / "replays"
ROOT = Path(__file__).resolve().parents[2]
SLOW_RUNS = 40

CASES = [(name, label) for name, row in ROWS.items() for label in ("default", "stress", "seed")
         if getattr(row, label) is not None]


def _explore(name: str, label: str, runs: int, window_ms: float | None = None, jobs: int = 1):
    row = ROWS[name]
    t = getattr(row, label)
    if window_ms is not None:
        t = dataclasses.replace(t, window_ms=window_ms)
    return explore_robot(t, runs=runs, detectors=robot_detectors(stop="never"),
                         fail_on="failure", jobs=jobs, minimize_failure=False)


def _judge(name: str, label: str, res) -> None:
    row = ROWS[name]
    expect = row.refuted.get(label)
    if expect is None:
        assert not res.failed, f"{row.resource} ({label}): {res.finding}"
        return
    kind, _hazard = expect
    assert res.failed and res.finding.kind == "check", res
    assert f"[{kind}]" in res.finding.message and row.resource in res.finding.message


@pytest.mark.parametrize("name,label", CASES, ids=[f"{n}-{lb}" for n, lb in CASES])
def test_row_short(name: str, label: str) -> None:
    _judge(name, label, _explore(name, label, runs=2, window_ms=300.0))


@pytest.mark.slow
@pytest.mark.parametrize("name,label", CASES, ids=[f"{n}-{lb}" for n, lb in CASES])
def test_row(name: str, label: str) -> None:
    res = _explore(name, label, runs=SLOW_RUNS, jobs=2)
    _judge(name, label, res)
    if not res.failed:
        assert res.runs == SLOW_RUNS


def test_rows_without_a_shipped_target_say_why() -> None:
    row = ROWS["pose_tags"]
    assert row.default is None and row.stress is None and "seed profile" in row.not_checked
    assert row.seed is not None


REFUTED = [(name, label) for name, row in ROWS.items() for label in row.refuted]


@pytest.mark.parametrize("name,label", REFUTED, ids=[f"{n}-{lb}" for n, lb in REFUTED])
def test_the_refuting_schedule_replays(name: str, label: str) -> None:
    rep = RobotReplay.load(REPLAYS / f"{name}_{label}.json")
    if rep.scenario is not None:
        rep.scenario = str(ROOT / rep.scenario)
    run = rep.run()
    # the failure must still show (the regression); the event hash is the golden digest of the
    # whole window, which any change of the firmware's timing moves (refresh the files with
    # ``python -m tests.races.make_row_replays``), so it is not asserted here
    assert run.reproduced, run
    kind, _ = ROWS[name].refuted[label]
    assert f"[{kind}]" in run.finding.message
