"""What the platform models cost the emulator: the watchdogs and the ESP-IDF system tasks.

``python -m bench.platform_bench [SECONDS] [RUNS]`` runs the default scenario for SECONDS
(default 16) RUNS times (default 5) in each of three builds, alternating so that the machine's
load hits all alike: everything on (the default), the watchdogs off, the system tasks off. It
prints the median CPU seconds of this process per run and each build's ratio to the default;
figures only.
"""

from __future__ import annotations

import statistics
import sys
import time

from robot.assembly import build_robot

BUILDS = ("default", "no watchdogs", "no system tasks")


def cpu_of(build: str, seconds: float) -> float:
    """CPU seconds of one run of ``seconds`` virtual seconds in ``build``."""
    robot = build_robot(watchdogs=build != "no watchdogs")
    robot.net.system_tasks = build != "no system tasks"
    c0 = time.process_time()
    robot.run(until_ms=seconds * 1000)
    cpu = time.process_time() - c0
    robot.close()
    return cpu


def main(argv: list[str]) -> None:
    seconds = float(argv[0]) if argv else 16.0
    runs = int(argv[1]) if len(argv) > 1 else 5
    got: dict[str, list[float]] = {b: [] for b in BUILDS}
    for _ in range(runs):
        for b in BUILDS:
            got[b].append(cpu_of(b, seconds))
    base = statistics.median(got["default"])
    print(f"default scenario, {seconds:g} s, median of {runs} alternating runs (CPU seconds)")
    for b in BUILDS:
        m = statistics.median(got[b])
        print(f"  {b:16s} {m:7.3f} s   x{m / base:.3f} of the default")


if __name__ == "__main__":
    main(sys.argv[1:])
