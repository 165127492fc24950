"""PoseBus.h: the single shared Pose2D, each call a whole-struct copy inside a spinlock.

The three fields are instrumented (``PoseBus.pose.x_mm`` ...) so the race detectors see every
access; get/update/reset each hold ``mux_`` (portENTER_CRITICAL) as the firmware does. In this
build only OdomService writes it, as get -> replace yaw -> update: two critical sections (H13).
`update_yaw` is the one-section read-modify-write that fix h13 uses (odom), and with
``rmw_updates`` (fix h13, PoseService) `update` reads the pose inside its section too.
"""

from __future__ import annotations

from emu.freertos import portENTER_CRITICAL, portEXIT_CRITICAL, portMUX_TYPE
from emu.shared import SharedStruct
from services.config.c_numbers import f32
from services.core.odometry_lib import Pose2D


class PoseBus:
    """Thread-safe Pose2D store (x_mm forward, y_mm left, yaw_rad CCW)."""

    def __init__(self, name: str = "PoseBus") -> None:
        self.mux_ = portMUX_TYPE(f"{name}.mux_")
        self.pose_ = SharedStruct(f"{name}.pose", x_mm=0.0, y_mm=0.0, yaw_rad=0.0)
        self.rmw_updates = False  # fix h13: update reads the pose inside its section first

    def get(self) -> Pose2D:
        """A copy of the pose (one critical section)."""
        portENTER_CRITICAL(self.mux_)
        s = self.pose_.snapshot()
        portEXIT_CRITICAL(self.mux_)
        return Pose2D(s["x_mm"], s["y_mm"], s["yaw_rad"])

    def update(self, p: Pose2D) -> None:
        """Replace the whole pose (one critical section). With ``rmw_updates`` (fix h13) the
        section reads the pose before it writes: the writer's get -> modify -> update merged
        into one section, so nothing it read earlier is written back."""
        portENTER_CRITICAL(self.mux_)
        if self.rmw_updates:
            self.pose_.snapshot()
        self.pose_.update(x_mm=f32(p.x_mm), y_mm=f32(p.y_mm), yaw_rad=f32(p.yaw_rad))
        portEXIT_CRITICAL(self.mux_)

    def reset(self) -> None:
        """Zero the pose."""
        portENTER_CRITICAL(self.mux_)
        self.pose_.update(x_mm=0.0, y_mm=0.0, yaw_rad=0.0)
        portEXIT_CRITICAL(self.mux_)

    def update_yaw(self, yaw_rad: float) -> None:
        """Fix h13: replace only the yaw, read-modify-write inside one critical section."""
        portENTER_CRITICAL(self.mux_)
        s = self.pose_.snapshot()
        self.pose_.update(x_mm=s["x_mm"], y_mm=s["y_mm"], yaw_rad=f32(yaw_rad))
        portEXIT_CRITICAL(self.mux_)

    def peek(self) -> Pose2D:
        """The pose without reporting accesses or locking (host side, assertions after a run)."""
        s = self.pose_.peek()
        return Pose2D(s["x_mm"], s["y_mm"], s["yaw_rad"])
