"""The README's worked robot race test, as it is printed there (kept honest by running it)."""

from hypothesis import given

from emu.testing import race_settings, robot_schedules, run_schedule
from robot.robot_explore import RobotTarget


def odom_keeps_publishing(robot):
    """Odometry published the yaw within the last 100 ms of the window."""
    fw = robot.kernel.locals["firmware"]
    last = fw.odom.stats.publish_ns[-1] if fw.odom.stats.publish_ns else 0
    assert robot.kernel.now_ns - last <= 100_000_000, "odom stopped publishing"


ROBOT = RobotTarget(fixes=("h2",), after_ms=4800, window_ms=200, profile="shipped",
                    check=odom_keeps_publishing)


@race_settings(max_examples=6)
@given(robot_schedules(ROBOT))
def test_odometry_survives_any_schedule_while_driving(schedule):
    run_schedule(ROBOT, schedule, accept=["known"])
