"""The atomicity detector: a read-modify-write split over two critical sections (H13)."""

from __future__ import annotations

from typing import Any

import pytest

from emu.detectors import DetectorSet
from emu.detectors.atomicity import Atomicity, object_of
from emu.explore import explore
from emu.freertos import cpu_us, portENTER_CRITICAL, portEXIT_CRITICAL, portMUX_TYPE, vTaskDelay
from emu.kernel import Kernel
from emu.shared import Shared, SharedStruct
from emu.strategies import Perturb
from robot.robot_explore import RobotTarget, explore_robot
from tests.races.robot_rigs import atomic_pose_writer_rig, pose_writer_rig
from tests.races.zoo._util import spawn


def _program(split: bool, writer_first_ms: int = 1, writer: tuple[int, int] = (2, 1)) -> Any:
    """Task 'rmw' adds 1 to s.a (split: read and write in two sections); 'w' sets s.b."""
    def app_main() -> None:
        mux = portMUX_TYPE("mux")
        s = SharedStruct("S", a=0, b=0)

        def rmw(_: Any) -> None:
            for _i in range(4):
                if split:
                    portENTER_CRITICAL(mux)
                    a = s.a
                    portEXIT_CRITICAL(mux)
                    cpu_us(50)
                    portENTER_CRITICAL(mux)
                    s.a = a + 1
                    portEXIT_CRITICAL(mux)
                else:
                    portENTER_CRITICAL(mux)
                    s.a = s.a + 1
                    portEXIT_CRITICAL(mux)
                vTaskDelay(2)
            while True:
                vTaskDelay(1000)

        def write(_: Any) -> None:
            vTaskDelay(writer_first_ms)
            for _i in range(3):
                portENTER_CRITICAL(mux)
                s.b = s.b + 10
                portEXIT_CRITICAL(mux)
                vTaskDelay(4)  # writes at 1, 5, 9 ms: between the rmw rounds at 0, 2, 4, 6 ms
            while True:
                vTaskDelay(1000)
        spawn(rmw, "rmw", 2, 0)
        spawn(write, "w", *writer)
    return app_main


def _findings(app_main: Any, plan: Any = (), predict: bool = True) -> list[Any]:
    k = Kernel(strategy=Perturb(plan),
               monitors=[DetectorSet([Atomicity(predict)], stop="never")], stop_on="never")
    k.run(app_main, until_ms=20)
    return [f for f in k.findings if f.kind == "atomicity"]


def test_object_of_groups_struct_fields():
    assert object_of(Shared("PoseBus.pose.x_mm", 0)) == "PoseBus.pose"
    assert object_of(Shared("flag", 0)) == "flag"


def test_split_read_modify_write_is_predicted_on_the_nominal_schedule():
    fs = _findings(_program(split=True))
    assert len(fs) == 1
    f = fs[0]
    assert f.severity == "error" and set(f.tasks) == {"rmw", "w"}
    assert "'S'" in f.message and "two critical sections of 'mux'" in f.message
    assert "would be lost" in f.message and f.data["observed"] is False
    assert all("test_atomicity.py" in s for s in f.sites)


@pytest.mark.parametrize("prio,core,predicted", [(1, 0, False), (2, 0, True), (3, 0, True),
                                                 (1, 1, True)])
def test_only_a_writer_that_can_run_in_the_gap_is_predicted(prio, core, predicted):
    """A lower-priority writer pinned to the splitter's core cannot preempt it in the gap."""
    fs = _findings(_program(split=True, writer=(prio, core)))
    assert bool(fs) is predicted


def test_the_atomic_twin_is_quiet():
    assert _findings(_program(split=False)) == []


def test_a_single_writer_is_quiet():
    """H13 is latent without a second writer: the split alone is not reported."""
    def app_main() -> None:
        mux = portMUX_TYPE("mux")
        s = SharedStruct("S", a=0)

        def rmw(_: Any) -> None:
            while True:
                portENTER_CRITICAL(mux)
                a = s.a
                portEXIT_CRITICAL(mux)
                portENTER_CRITICAL(mux)
                s.a = a + 1
                portEXIT_CRITICAL(mux)
                vTaskDelay(2)
        spawn(rmw, "rmw", 2, 0)
    assert _findings(app_main) == []


def test_an_interleaved_write_is_reported_as_observed():
    """The writer's write landing between the two sections is a lost update, seen as such."""
    prog = _program(split=True)
    assert _findings(prog, predict=False) == []  # nominally the writes miss the gap
    res = explore(prog, runs=200, until_ms=20, detectors=DetectorSet([Atomicity(False)]))
    assert res.failed and res.finding.kind == "atomicity", res
    assert res.finding.data.get("observed", True) and "was lost" in res.finding.message
    assert res.runs <= 200 and len(res.plan) >= 1


# ---------------------------------------------------------------------- the robot (H13)

QUIET = ["H2", "H5", "H7", "H12"]  # the other known findings (H13 is what is looked for)
SHIPPED = "shipped"  # the public main.cpp's build: no PoseService (the rigs stand in for it)


def test_h13_is_reported_on_the_robot_with_a_second_pose_writer():
    t = RobotTarget(fixes=("h2",), after_ms=4000, window_ms=60, rig=atomic_pose_writer_rig,
                    profile=SHIPPED)
    res = explore_robot(t, runs=3, accept=QUIET, minimize_failure=False)
    assert res.failed and res.runs == 1, res  # on the nominal schedule
    f = res.finding
    assert f.kind == "atomicity" and "'PoseBus.pose'" in f.message
    assert f.tasks == ("odom", "poseXY")
    assert all(s.startswith("services/odom_service.py:") for s in f.sites[:2]), f.sites
    assert f.sites[2].startswith("tests/races/robot_rigs.py:")


def test_fix_h13_with_an_atomic_writer_is_quiet_on_the_robot():
    t = RobotTarget(fixes=("h2", "h13"), after_ms=4000, window_ms=60,
                    rig=atomic_pose_writer_rig, profile=SHIPPED)
    res = explore_robot(t, runs=4, accept=QUIET)
    assert not res.failed, res


def test_the_pose_service_like_writer_is_a_split_too():
    """PoseService's own get -> update (core 1, priority 2): odom preempts it in the gap; odom's
    split is not predicted, as the lower-priority writer on its core cannot run in its gap."""
    t = RobotTarget(fixes=("h2", "h13"), after_ms=4000, window_ms=60, rig=pose_writer_rig,
                    profile=SHIPPED)
    res = explore_robot(t, runs=2, accept=QUIET, minimize_failure=False)
    assert res.failed and res.finding.kind == "atomicity"
    assert res.finding.tasks == ("pose", "odom")


@pytest.mark.parametrize("fixes", [(), ("h2",)])
def test_h13_is_quiet_on_the_robot_without_the_rig(fixes):
    t = RobotTarget(fixes=fixes, after_ms=4000, window_ms=60, profile=SHIPPED)
    res = explore_robot(t, runs=2, accept=QUIET)
    assert not res.failed, res
