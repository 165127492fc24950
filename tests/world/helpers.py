"""Shared helpers for the world tests: scenario builders and the firmware's tag geometry."""

from __future__ import annotations

import math

import numpy as np

from world import World, parse_scenario
from world.drive import mix

EXACT_DRIVE = """
[drive]
variation = false
lag = 1.0
"""


def scenario_text(*sections: str, width: float = 4000.0, height: float = 4000.0,
                  x: float = 2000.0, y: float = 2000.0, yaw_deg: float = 0.0) -> str:
    """TOML for a scenario in an arena of the given size, with extra sections appended."""
    return "\n".join([
        "duration_ms = 10000",
        "[arena]", f"width_mm = {width}", f"height_mm = {height}",
        "[robot]", f"x_mm = {x}", f"y_mm = {y}", f"yaw_deg = {yaw_deg}",
        *sections,
    ])


def make_world(*sections: str, **kwargs: float) -> World:
    """A World of `scenario_text(...)`."""
    return World(parse_scenario(scenario_text(*sections, **kwargs), "test"))


def drive_for(world: World, long: float, lat: float, rot: float, seconds: float) -> None:
    """Apply a body command through MotionLib's mix for a time, from the world's current time."""
    world.set_motor_duties(mix(long, lat, rot))
    world.advance_to(world.now_ns + round(seconds * 1e9))


def firmware_tag_geometry(corners: np.ndarray, f: float, cx: float, cy: float,
                          tag_size_mm: float) -> tuple[float, float, float]:
    """AprilTagService's az_deg, dist_mm, tag_yaw_deg (svc-vision.md §5.5) from pupil-apriltags
    corners (bottom-left, bottom-right, top-right, top-left in the tag's frame)."""
    bl, br, tr, tl = (np.asarray(c, float) for c in corners)
    cx_px = (tl[0] + tr[0] + br[0] + bl[0]) / 4
    az = math.degrees(math.atan2(cx_px - cx, f))
    left, right = np.linalg.norm(tl - bl), np.linalg.norm(tr - br)
    top, bottom = np.linalg.norm(tl - tr), np.linalg.norm(br - bl)
    g = math.sqrt(left * right) if left > 0.5 and right > 0.5 else 0.0
    dist = f * tag_size_mm / g if g > 0.5 else 9999.0
    vmean = (left + right) / 2
    c = min(1.0, ((top + bottom) / 2) / vmean) if vmean > 1 else 1.0
    yaw = (1 if right >= left else -1) * math.degrees(math.acos(c))
    return az, dist, yaw
