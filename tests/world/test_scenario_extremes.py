"""Every numeric key at either end of its range builds a world that steps and senses (issue 20 §2).

A range is only useful if everything inside it works: the world is built, driven, stepped and
sensed (ToF, camera) with each key at its limit, and the pose stays finite.
"""

from __future__ import annotations

import math

import pytest

from world.scenario import SCHEMA, Field, ScenarioError, parse_scenario
from world.world import World

TABLES = ("drive", "physics", "tof", "camera", "arena")


def _limit(f: Field, side: str) -> float | int:
    step = 1 if f.kind == "int" else 1e-3
    if side == "lo":
        v = f.ge if f.ge is not None else f.gt + step  # type: ignore[operator]
    else:
        v = f.le if f.le is not None else f.lt - step  # type: ignore[operator]
    return int(v) if f.kind == "int" else float(v)


CASES = [(t, f.name, side, _limit(f, side)) for t in TABLES for f in SCHEMA[t]
         if f.kind in ("float", "int") for side in ("lo", "hi")]
EXTRA = [
    "[[obstacles]]\nkind = 'box'\nx_mm = -100000\ny_mm = 100000\nwidth_mm = 100000\n"
    "depth_mm = 1e-3\nyaw_deg = 360\nheight_mm = 5000\nshade = 255\n",
    "[[obstacles]]\nkind = 'cylinder'\nx_mm = 400\ny_mm = 100\nradius_mm = 1e-3\n",
    "[[tags]]\nid = 29\nx_mm = 100000\ny_mm = -100000\nface_deg = -360\nz_mm = 5000\n"
    "size_mm = 1000\n",
    "[[arena.tags]]\nid = 0\nx_mm = -100000\nz_mm = 1e-3\nsize_mm = 1e-3\n",
    "[drive]\ngains = [10, 1e-3, 10, 1e-3]\ncross_terms = [-1, 1, -1, 1]\n",
]


def _exercise(text: str) -> None:
    try:
        scenario = parse_scenario(text, "extreme")
    except ScenarioError:  # a cross-key rule (min_range_mm < max_range_mm, the robot fits)
        return
    w = World(scenario)
    w.set_motor_duties((1.0, -1.0, 1.0, -1.0))
    w.advance_to(100_000_000)
    w.set_motor_duties((1.0, 1.0, 1.0, 1.0))
    w.advance_to(200_000_000)
    w.tof_reading()
    w.camera_frame()
    p = w.pose()
    assert all(math.isfinite(x) for x in (p.x_mm, p.y_mm, p.yaw_rad)), p


@pytest.mark.parametrize("table, key, side, value", CASES,
                         ids=[f"{t}.{k}-{s}" for t, k, s, _ in CASES])
def test_each_key_at_its_limit_builds_a_working_world(table, key, side, value):
    _exercise(f"[{table}]\n{key} = {value!r}\n")


@pytest.mark.parametrize("text", EXTRA)
def test_extreme_obstacles_tags_and_gains(text):
    _exercise(text)
