"""OdometryLib: the Pose2D type and Odometry2D dead-reckoning integrator (OdometryLib.h/.cpp).

Frame: x forward, y left (mm), yaw counter-clockwise positive (rad). Odometry2D is unused in
the firmware build; it is ported with its defect: the third argument of `integrate` is an
absolute yaw in degrees although the header calls it a yaw delta in radians.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from services.config.c_numbers import f32

PI = math.pi
TWO_PI = 2.0 * math.pi


@dataclass
class Pose2D:
    """Robot pose: x_mm forward, y_mm left, yaw_rad CCW (all C floats)."""

    x_mm: float = 0.0
    y_mm: float = 0.0
    yaw_rad: float = 0.0

    def copy(self) -> Pose2D:
        """Whole-struct copy (what PoseBus hands out)."""
        return replace(self)


class Odometry2D:
    """Integrates body-frame displacements into a world pose using the previous heading."""

    def __init__(self) -> None:
        self._pose = Pose2D()

    def reset(self) -> None:
        """Zero the pose."""
        self._pose = Pose2D()

    def integrate(self, dx_b: float, dy_b: float, third: float) -> None:
        """Rotate (dx_b, dy_b) by the old yaw into the world, then set yaw = third deg (defect)."""
        p = self._pose
        c, s = f32(math.cos(p.yaw_rad)), f32(math.sin(p.yaw_rad))
        p.x_mm = f32(p.x_mm + f32(f32(c * dx_b) - f32(s * dy_b)))
        p.y_mm = f32(p.y_mm + f32(f32(s * dx_b) + f32(c * dy_b)))
        yaw = f32(third * PI / 180.0)
        if yaw > PI:
            yaw = f32(yaw - TWO_PI)
        elif yaw < -PI:
            yaw = f32(yaw + TWO_PI)
        p.yaw_rad = yaw

    def get_pose(self) -> Pose2D:
        """The pose as getPose returns it: yaw converted to degrees (in the yaw field) [defect]."""
        p = self._pose
        return Pose2D(p.x_mm, p.y_mm, f32(p.yaw_rad * 180.0 / PI))

    @property
    def pose(self) -> Pose2D:
        """A copy of the internal pose with yaw in radians."""
        return self._pose.copy()
