"""DriveDefs.hpp: the DriveDir enum (shared with the host) and its command-vector mapping.

`drive_vector` is MotionService::setCommand's mapping (MotionService.cpp:43-54): speed clamped to
[-1, 1] (NaN passes, as C comparisons do), then a (longitudinal, lateral, rotational) vector;
a value above 6 matches no case and yields None (the previous command stays in force).
"""

from __future__ import annotations

from enum import IntEnum


class DriveDir(IntEnum):
    """Discrete drive directions with the firmware's numeric values."""

    STOP = 0
    FWD = 1
    BACK = 2
    STRAFE_L = 3
    STRAFE_R = 4
    TURN_L = 5
    TURN_R = 6


DRIVE_SIGNS: dict[DriveDir, tuple[int, int, int]] = {
    DriveDir.STOP: (0, 0, 0),
    DriveDir.FWD: (1, 0, 0),
    DriveDir.BACK: (-1, 0, 0),
    DriveDir.STRAFE_L: (0, -1, 0),  # lateral is +right
    DriveDir.STRAFE_R: (0, 1, 0),
    DriveDir.TURN_L: (0, 0, 1),  # rotational is +CCW
    DriveDir.TURN_R: (0, 0, -1),
}


def clamp_unit(x: float) -> float:
    """Clamp to [-1, 1] with C comparison semantics (NaN is returned unchanged)."""
    return -1.0 if x < -1.0 else 1.0 if x > 1.0 else x


def drive_dir(value: int) -> DriveDir | None:
    """The DriveDir for a raw u8, or None for values the firmware does not handle (> 6)."""
    try:
        return DriveDir(value)
    except ValueError:
        return None


def drive_vector(dir_value: int, speed: float) -> tuple[float, float, float] | None:
    """setCommand(dir, speed) as a (longitudinal, lateral, rotational) vector, or None."""
    d = drive_dir(dir_value)
    if d is None:
        return None
    s = clamp_unit(speed)
    lon, lat, rot = ((s if c > 0 else -s) if c else 0.0 for c in DRIVE_SIGNS[d])
    return (lon, lat, rot)
