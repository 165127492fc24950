"""Real-time factor of the whole emulated robot on the default scenario, tracing off and on.

``python -m bench.robot_bench [SECONDS]`` prints emulated seconds per wall second for the
default scenario (boot included) with no monitor, with the run summary's light monitor, and
with the trace recorder; figures only.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import Any

from emu.assembly import build_robot
from emu.run_summary import RunSummary


def measure(seconds: float, monitors: Callable[[], list[Any]]) -> float:
    """Emulated seconds per wall second for one run of ``seconds`` virtual seconds."""
    mons = monitors()
    robot = build_robot(monitors=mons)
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
    return 0


if __name__ == "__main__":
    sys.exit(main())
