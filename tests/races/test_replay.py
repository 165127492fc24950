"""Every failure the zoo's explorations find reproduces exactly from its saved file, in a fresh
process; replay files are versioned and a changed program is reported as a divergence."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
from hypothesis import given

from emu.explore import REPLAY_VERSION, Replay, explore
from emu.freertos import vTaskDelete
from emu.testing import Schedule, ScheduleFailure, fails, race_settings, run_schedule, schedules
from tests.races.zoo import ZOO, Bug, Way
from tests.races.zoo import lost_update as lu

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _ways() -> list[object]:
    out = []
    for b in ZOO:
        for tag, way in (("detect", b.detect), ("manifest", b.manifest)):
            if way is not None:
                out.append(pytest.param(b, way, id=f"{b.name}-{tag}"))
    return out


def _found(bug: Bug, way: Way, tmp_path: object) -> str:
    m = bug.module
    res = explore(m.buggy, runs=way.budget, until_ms=m.UNTIL_MS, check=getattr(m, "check", None),
                  detectors="default" if way.detectors else None)
    assert res.failed and res.replay is not None
    return res.replay.save(os.path.join(str(tmp_path), f"{bug.name}.json"))


@pytest.mark.parametrize(("bug", "way"), _ways())
def test_failure_reproduces_in_fresh_process(bug: Bug, way: Way, tmp_path: object) -> None:
    path = _found(bug, way, tmp_path)
    p = subprocess.run([sys.executable, "-m", "robot.cli", "replay", path], cwd=str(tmp_path),
                       capture_output=True, text=True, timeout=120,
                       env={**os.environ, "PYTHONPATH": ""})
    assert p.returncode == 0, p.stdout + p.stderr
    assert "reproduced exactly" in p.stdout, p.stdout
    assert f"[{way.kind}]" in p.stdout


def test_replay_round_trips_and_is_versioned(tmp_path: object) -> None:
    res = explore(lu.buggy, runs=300, until_ms=lu.UNTIL_MS, check=lu.check, detectors=None)
    assert res.replay is not None
    path = res.replay.save(os.path.join(str(tmp_path), "r.json"))
    d = json.load(open(path))
    assert d["format"] == "bugbot-replay" and d["version"] == REPLAY_VERSION
    again = Replay.load(path)
    assert again == res.replay
    run = again.run()
    assert run.reproduced and run.same_hash and run.divergence is None
    d["version"] = REPLAY_VERSION + 1
    with open(path, "w") as f:
        json.dump(d, f)
    with pytest.raises(ValueError, match="version"):
        Replay.load(path)


def _ends_at_once() -> None:
    vTaskDelete(None)


def test_replay_detects_divergence() -> None:
    res = explore(lu.buggy, runs=300, until_ms=lu.UNTIL_MS, check=lu.check, detectors=None)
    assert res.replay is not None
    run = res.replay.run(_ends_at_once)  # a program without choice points: no hold is reached
    assert run.divergence is not None and "reached 0 of the 1" in run.divergence
    assert not run.reproduced


def test_hypothesis_failure_report_names_finding_and_replay_file(tmp_path: object) -> None:
    @race_settings(max_examples=200)
    @given(schedules(lu.buggy, until_ms=lu.UNTIL_MS))
    def prop(schedule: object) -> None:
        run_schedule(lu.buggy, schedule, until_ms=lu.UNTIL_MS, check=lu.check, detectors=None,
                     replay_dir=str(tmp_path), name="lost_update")

    with pytest.raises(ScheduleFailure) as info:
        prop()
    err = info.value
    assert err.finding.kind == "check"
    assert 1 <= len(err.schedule) <= 2 and err.schedule.seed is None
    for i in range(len(err.schedule)):  # 1-minimal
        fewer = Schedule(err.schedule.plan[:i] + err.schedule.plan[i + 1:])
        assert not fails(lu.buggy, fewer, until_ms=lu.UNTIL_MS, check=lu.check, detectors=None)
    assert err.replay_path and os.path.exists(err.replay_path)
    assert "bugbot-emu replay" in str(err) and "an increment was lost" in str(err)
    assert Replay.load(err.replay_path).run().reproduced


def test_replay_writes_a_trace(tmp_path: object) -> None:
    pytest.importorskip("emu.trace.recorder")
    res = explore(lu.buggy, runs=300, until_ms=lu.UNTIL_MS, check=lu.check, detectors=None)
    assert res.replay is not None
    path = res.replay.save(os.path.join(str(tmp_path), "r.json"))
    out = os.path.join(str(tmp_path), "trace.json")
    p = subprocess.run([sys.executable, "-m", "robot.cli", "replay", path, "--trace", out],
                       cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "reproduced exactly" in p.stdout and os.path.getsize(out) > 0
