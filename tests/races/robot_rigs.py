"""Test rigs for robot race tests: a second PoseBus writer standing in for PoseService.

PoseService (the EKF, firmware-tasks.md: task "pose", core 1, priority 2, a 20 ms
xTaskDelayUntil period) is not instantiated in the firmware and not yet ported; these rigs add a
task that writes PoseBus, so H13 (a read-modify-write of PoseBus in two critical sections) has
the second writer the hazard needs. ``pose_writer_rig`` publishes as PoseService does (read
PoseBus, overwrite x and y, write it back: get + update) from PoseService's core and priority;
odom (core 1, priority 3) preempts it between the two, and the writer's update puts back a stale
yaw. ``atomic_pose_writer_rig`` writes x and y alone in one critical section from core 0: that
write can land between odom's own get and update (H13 as firmware-locking.md states it), and
with fix h13 (odom's one-section update_yaw) nothing is split any more (the atomic twin).
"""

from __future__ import annotations

from typing import Any

from emu.freertos import (
    pdMS_TO_TICKS,
    portENTER_CRITICAL,
    portEXIT_CRITICAL,
    vTaskDelay,
    xTaskCreatePinnedToCore,
    xTaskDelayUntil,
    xTaskGetTickCount,
)
from services.config.c_numbers import f32
from services.core.odometry_lib import Pose2D
from services.main import current_firmware

TASK = ("pose", 4096, 2, 1)  # name, stack, priority, core (PoseService.cpp:6-15)
ATOMIC_TASK = ("poseXY", 4096, 2, 0)  # the atomic writer: the other core
PERIOD_MS = 20
STEP_MM = 1.5  # what the writer adds to x each period (a robot creeping forward)


def _writer(atomic: bool) -> Any:
    def task(_arg: Any) -> None:
        fw = current_firmware()
        while fw is None or getattr(fw, "pose", None) is None:
            vTaskDelay(pdMS_TO_TICKS(10))
            fw = current_firmware()
        bus = fw.pose
        x = 0.0
        last = [xTaskGetTickCount()]
        while True:
            x += STEP_MM
            if atomic:
                portENTER_CRITICAL(bus.mux_)
                bus.pose_.update(x_mm=f32(x), y_mm=f32(0.0))
                portEXIT_CRITICAL(bus.mux_)
            else:
                p = bus.get()
                bus.update(Pose2D(x, 0.0, p.yaw_rad))
            xTaskDelayUntil(last, pdMS_TO_TICKS(PERIOD_MS))
    return task


def _rig(robot: Any, atomic: bool) -> None:
    app = robot.app

    def rigged() -> None:
        name, stack, prio, core = ATOMIC_TASK if atomic else TASK
        xTaskCreatePinnedToCore(_writer(atomic), name, stack, None, prio, None, core)
        app()
    robot.app = rigged


def pose_writer_rig(robot: Any) -> None:
    """Add a PoseService-like writer: get -> overwrite x, y -> update (two sections)."""
    _rig(robot, atomic=False)


def atomic_pose_writer_rig(robot: Any) -> None:
    """Add a writer of x and y in one critical section (no read-modify-write), on core 0."""
    _rig(robot, atomic=True)


def x_is_the_writers(robot: Any) -> bool:
    """After the window PoseBus x holds the writer's latest value (no update of it was lost)."""
    fw = current_firmware_of(robot)
    return fw is not None and fw.pose.peek().x_mm > 0.0


def current_firmware_of(robot: Any) -> Any:
    return robot.kernel.locals.get("firmware")


def no_hold_over_500us(robot: Any) -> bool:
    """A check some PCT schedules fail: no hold longer than 500 µs in the window."""
    return all(not (kind == "delay" and a > 500) for _i, kind, a in robot.kernel.choice_log)


GRID_READER = ("lidarProj", 4096, 2, 0)  # a LidarProjector stand-in: core 0, priority 2
GRID_PERIOD_MS = 33  # one ToF frame at 30 Hz


def grid_reader_rig(robot: Any) -> None:
    """Add a LidarProjector-like reader (not instantiated in the firmware): every frame period
    it copies the LidarService grid and reads its generation through the service's accessors
    (each under the service's ``mux_``), as the projector's consumer would."""
    app = robot.app

    def reader(_arg: Any) -> None:
        fw = current_firmware()
        while fw is None or getattr(fw, "lidar", None) is None:
            vTaskDelay(pdMS_TO_TICKS(10))
            fw = current_firmware()
        grid = [0] * 64
        last = [xTaskGetTickCount()]
        while True:
            if fw.lidar.get_grid(grid):
                fw.lidar.generation()
            xTaskDelayUntil(last, pdMS_TO_TICKS(GRID_PERIOD_MS))

    def rigged() -> None:
        name, stack, prio, core = GRID_READER
        xTaskCreatePinnedToCore(reader, name, stack, None, prio, None, core)
        app()
    robot.app = rigged
