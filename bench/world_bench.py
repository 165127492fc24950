"""Benchmark of the world alone: wall time per emulated second (`python -m bench.world_bench`).

Plays a scenario's drive pattern open-loop (world.playback) and samples the world the way the
device models will: IMU truth at 200 Hz, ToF frames at 15 Hz, camera frames at 5 Hz with tag
detection. Prints figures only.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from typing import Any

from services.drivers.aruco_lite import make_detector
from world import World, default_scenario, load_scenario
from world.drive import mix
from world.scenario import Scenario

IMU_NS = 5_000_000  # 200 Hz
TOF_NS = 66_666_667  # 15 Hz
CAMERA_NS = 200_000_000  # 5 Hz


def run(scenario: Scenario, seconds: float, tof: bool, camera: bool,
        duties: Callable[[int], tuple[float, float, float, float] | None] | None = None) -> float:
    """Wall seconds per emulated second for one configuration."""
    from world.playback import duty_schedule

    world = World(scenario)
    detector = make_detector() if camera else None
    end = round(seconds * 1e9)
    events = duty_schedule(scenario) if duties is None else []
    next_tof, next_cam, i = 0, 0, 0
    start = time.perf_counter()
    for t in range(0, end + 1, IMU_NS):
        world.advance_to(t)
        if duties is not None:
            d = duties(t)
            if d is not None:
                world.set_motor_duties(d)
        while i < len(events) and events[i][0] <= t:
            world.set_motor_duties(events[i][1])
            i += 1
        world.imu_truth()
        if tof and t >= next_tof:
            world.tof_truth()
            next_tof += TOF_NS
        if detector is not None and t >= next_cam:
            detector.detect(world.camera_frame())
            next_cam += CAMERA_NS
    return (time.perf_counter() - start) / seconds


def _pushing(t: int) -> tuple[float, float, float, float] | None:
    """Drive diagonally into a corner and keep pushing (worst case: pymunk contact steps)."""
    return mix(0.8, -0.5, 0.2) if t == 0 else None


def main(argv: list[str] | None = None) -> None:
    """Print wall ms per emulated second for the three configurations (and the contact case),
    then the camera set-up figures."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--scenario", help="scenario TOML (default: the built-in one)")
    parser.add_argument("--seconds", type=float, help="emulated seconds (default: duration)")
    args = parser.parse_args(argv)
    scenario = load_scenario(args.scenario) if args.scenario else default_scenario()
    seconds = args.seconds or scenario.duration_ms / 1000
    rows = [
        ("physics alone (IMU truth at 200 Hz)", dict(tof=False, camera=False)),
        ("physics + 15 Hz ToF", dict(tof=True, camera=False)),
        ("physics + ToF + 5 Hz camera + tag detection", dict(tof=True, camera=True)),
        ("physics, pushing into a corner (all contact)", dict(tof=False, camera=False,
                                                              duties=_pushing)),
    ]
    print(f"scenario {scenario.name!r}, {seconds:g} emulated s, "
          f"physics step {scenario.physics.step_ms:g} ms")
    for label, kwargs in rows:
        per_s = run(scenario, seconds, **kwargs)  # type: ignore[arg-type]
        print(f"  {label:46s} {per_s * 1e3:7.2f} ms per emulated s  ({1 / per_s:6.0f}x real time)")
    painter_groups_figures()


def painter_groups_figures(sizes: tuple[tuple[int, int], ...] = ((200, 100), (2000, 1000))
                           ) -> None:
    """Camera set-up (painter groups) on a grid of boxes with tags, against the scan of every
    obstacle for every tag that it replaced, in the same run."""
    from world.camera import _on_prism, _painter_groups
    print("camera painter groups (obstacles x tags): grid lookup vs scanning every obstacle")
    for n, t in sizes:
        arena = grid_arena(n, t)
        t0 = time.perf_counter()
        _, items = _painter_groups(arena)
        grid_s = time.perf_counter() - t0
        obstacles = [it for it in items if it.faces is not None]
        k = max(1, t // 20)  # the baseline on a sample of tags (it is quadratic)
        t0 = time.perf_counter()
        for tag in arena.tags[:k]:
            next((it for it in obstacles if _on_prism(tag, it)), None)
        scan_s = (time.perf_counter() - t0) * t / k
        print(f"  {n:5d} x {t:4d}: grid {grid_s * 1e3:8.1f} ms   scan (est.) {scan_s * 1e3:9.1f} ms"
              f"   ({scan_s / grid_s:5.0f}x)")


def grid_arena(n: int, t: int) -> Any:
    """``n`` boxes on a 45 mm grid and ``t`` tags, every other one on a box face."""
    from world.arena import Arena, Box, Tag
    boxes = tuple(Box(x=100 + (i % 100) * 45.0, y=100 + (i // 100) * 45.0, width=20.0,
                      depth=20.0, yaw=0.0, height=50.0, shade=100) for i in range(n))
    tags = tuple(Tag(id=j % 30, x=100 + (j % 100) * 45.0 + (10.0 if j % 2 == 0 else 22.0),
                     y=100 + (j // 100) * 45.0, z=25.0, face_rad=0.0, size=15.0)
                 for j in range(t))
    return Arena(width=5000.0, height=5000.0, wall_height=200.0, walls=(), boxes=boxes,
                 cylinders=(), tags=tags)


if __name__ == "__main__":
    main()
