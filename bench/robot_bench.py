"""Real-time factor of the whole emulated robot on the default scenario: tracing off/on, camera
off, profile shipped.

``python -m bench.robot_bench [SECONDS]`` prints emulated seconds per wall second for the
default scenario (boot included) with no monitor, with the run summary's light monitor, and
with the trace recorder; figures only.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any

from robot.assembly import build_robot
from robot.run_summary import RunSummary
from world.scenario import default_scenario


def camera_off() -> Any:
    """The default scenario without its {"camera":"on"}: the camera stays suspended."""
    sc = default_scenario()
    return replace(sc, timeline=tuple(e for e in sc.timeline
                                      if "camera" not in str(getattr(e.command, "text", ""))))


def measure(seconds: float, monitors: Callable[[], list[Any]], **build: Any) -> float:
    """Emulated seconds per wall second for one run of ``seconds`` virtual seconds."""
    mons = monitors()
    robot = build_robot(monitors=mons, **build)
    t0 = time.perf_counter()
    robot.run(until_ms=seconds * 1000)
    wall = time.perf_counter() - t0
    robot.close()
    for m in mons:
        if hasattr(m, "close"):
            m.close()
    return seconds / wall


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    seconds = float(argv[0]) if argv else 16.0
    from emu.trace import Recorder

    rows = (("tracing off", lambda: []),
            ("run summary monitor", lambda: [RunSummary()]),
            ("trace recorder on", lambda: [Recorder()]))
    best = {name: max(measure(seconds, mk) for _ in range(2)) for name, mk in rows}
    print(f"default scenario, {seconds:.0f} s virtual per run (boot included), best of 2:")
    for name, rtf in best.items():
        print(f"  {name:20s} {rtf:7.1f}x real time")
    off = best["tracing off"]
    print(f"  recording cost: {off / best['trace recorder on']:.2f}x the wall time of tracing off")
    flows = (("seed, camera off", {"scenario": camera_off()}),
             ("shipped, camera on", {"profile": "shipped"}))
    print("profiles and the camera (tracing off; the rows above are seed with the camera on):")
    for name, kw in flows:
        rtf = max(measure(seconds, lambda: [], **kw) for _ in range(2))
        print(f"  {name:20s} {rtf:7.1f}x real time ({off / rtf:.2f}x the wall time of "
              f"seed with the camera on)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
