"""Transforms.hpp: degree/radian helpers and the 2D rotation Rot2, in binary32 like the firmware."""

from __future__ import annotations

import math
from dataclasses import dataclass

from services.config.c_numbers import f32

PI = math.pi  # Arduino's PI (double); results are stored to float


def deg2rad(d: float) -> float:
    """Degrees to radians, d * pi / 180, rounded to float."""
    return f32(d * PI / 180.0)


def rad2deg(r: float) -> float:
    """Radians to degrees, r * 180 / pi, rounded to float."""
    return f32(r * 180.0 / PI)


@dataclass(frozen=True)
class Rot2:
    """Rotation by yaw psi: (x, y) -> (c*x - s*y, s*x + c*y), c and s held as floats."""

    c: float
    s: float

    @classmethod
    def from_yaw(cls, yaw_rad: float) -> Rot2:
        """Build from a yaw in radians (cosf/sinf)."""
        return cls(f32(math.cos(yaw_rad)), f32(math.sin(yaw_rad)))

    def apply(self, x: float, y: float) -> tuple[float, float]:
        """Rotate a vector, rounding each float operation."""
        return (f32(f32(self.c * x) - f32(self.s * y)),
                f32(f32(self.s * x) + f32(self.c * y)))
