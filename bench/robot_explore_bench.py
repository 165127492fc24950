"""Robot exploration benchmark: schedules per second forked from one boot against from scratch.

``python bench/robot_explore_bench.py [--runs N] [--scratch-runs M]`` explores the faithful robot
on the default scenario (boot to 4 s, then each schedule's window) with PCT and prints, for
100 ms and 500 ms windows, detectors off and on, ``-j 1`` and ``-j 2``: schedules per second
with fork snapshots (one boot per worker, a child per schedule) and from scratch (a boot per
schedule), and their ratio. The fork figures include each worker's boot; "steady" is the rate
once booted (the boot's share taken out, measured in the same run).

Goals on the 2-core development machine: fork at least 3x scratch for 500 ms windows; at least
20 robot schedules per second per core with detectors off.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from emu.snapshot import fork_available  # noqa: E402
from robot.robot_explore import (  # noqa: E402
    Booted,
    RobotTarget,
    WindowSpec,
    explore_robot,
    robot_detectors,
)

AFTER_MS = 4000.0
PROFILE: list[str | None] = [None]  # the firmware profile (--profile; None: the default)


def rate(window_ms: float, detectors: bool, jobs: int, snapshot: str, runs: int
         ) -> tuple[float, float, float]:
    """(schedules per wall second, steady schedules per wall second, schedules per CPU second)
    of one exploration; every schedule runs to the window's end. Steady: after the nominal
    window (the workers booted). CPU: this process and its waited-for children (workers and
    their forked children), so the figure holds on a machine others load too."""
    t = RobotTarget(after_ms=AFTER_MS, window_ms=window_ms, profile=PROFILE[0])
    dets = robot_detectors(stop="never") if detectors else None
    c0 = os.times()
    res = explore_robot(t, runs=runs, detectors=dets, fail_on="failure", jobs=jobs,
                        snapshot=snapshot, minimize_failure=False)
    c1 = os.times()
    assert not res.failed, res
    cpu = sum(c1[i] - c0[i] for i in range(4))
    return res.runs_per_s, res.steady_per_s, runs / cpu if cpu > 0 else float("inf")


def boot_s() -> float:
    """Wall seconds of one nominal boot to the window (the cost fork pays once per worker)."""
    t0 = time.perf_counter()
    b = Booted(WindowSpec(RobotTarget(after_ms=AFTER_MS, window_ms=100.0, profile=PROFILE[0]),
                          None))
    dt = time.perf_counter() - t0
    b.close()
    return dt


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=40, help="schedules per fork figure")
    ap.add_argument("--scratch-runs", type=int, default=6, help="schedules per scratch figure")
    ap.add_argument("--windows", default="100,500", help="window lengths in ms")
    ap.add_argument("--profile", default=None, help="firmware profile (default: the default)")
    args = ap.parse_args(argv)
    PROFILE[0] = args.profile
    if not fork_available():
        print("this platform does not fork: only from-scratch figures are meaningful")
        return 0
    boot_s()  # warm up: imports and first-use caches
    b = boot_s()
    from services.profiles import profile_of
    print(f"robot exploration, default scenario, profile {profile_of(args.profile).name}, "
          f"boot to {AFTER_MS:.0f} ms: one boot "
          f"{b:.2f} s wall; PCT depth 2; fork runs {args.runs}, scratch runs "
          f"{args.scratch_runs} per worker")
    print("  wall figures depend on the machine's load; per CPU second they do not")
    print(f"  {'window':>7s} {'dets':>4s} {'-j':>3s} {'fork/s':>7s} {'steady/s':>8s} "
          f"{'scratch/s':>9s} {'wall ratio':>10s} {'fork/cpu-s':>10s} {'scratch/cpu-s':>13s} "
          f"{'cpu ratio':>9s}")
    for w in (float(x) for x in args.windows.split(",")):
        for dets in (False, True):
            for jobs in (1, 2):
                fork, steady, fork_cpu = rate(w, dets, jobs, "fork", args.runs)
                scratch, _, scratch_cpu = rate(w, dets, jobs, "scratch",
                                               args.scratch_runs * jobs)
                print(f"  {w:5.0f}ms {'on' if dets else 'off':>4s} {jobs:3d} {fork:7.1f} "
                      f"{steady:8.1f} {scratch:9.2f} {fork / scratch:9.1f}x {fork_cpu:10.1f} "
                      f"{scratch_cpu:13.2f} {fork_cpu / scratch_cpu:8.1f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
