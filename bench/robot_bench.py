"""Real-time factor of the whole emulated robot on the default scenario: the camera on and off,
tracing off/on, profile shipped.

``python -m bench.robot_bench [SECONDS] [RUNS]`` (default: the scenario's 24 s, 3 runs) prints
emulated seconds per wall second (and per CPU second of this process, which a loaded machine
disturbs less) for the default scenario (boot included): first the seed build with the camera
on (the scenario's {"camera":"on"} at 4 s) and off, the median of RUNS runs each; where the
host time of a camera-on run goes, per task (the CPU time spent while each task's greenlet
runs: its port code and the kernel calls it makes; "scheduler" is the kernel's event loop
between them); then the monitors (none, the run summary's light monitor, the trace recorder)
and the shipped profile, best of 2; figures only.
"""

from __future__ import annotations

import statistics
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


def timed(seconds: float, monitors: Callable[[], list[Any]],
          **build: Any) -> tuple[float, float]:
    """Emulated seconds per wall second and per CPU second for one run of ``seconds``."""
    mons = monitors()
    robot = build_robot(monitors=mons, **build)
    t0, c0 = time.perf_counter(), time.process_time()
    robot.run(until_ms=seconds * 1000)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    robot.close()
    for m in mons:
        if hasattr(m, "close"):
            m.close()
    return seconds / wall, seconds / max(cpu, 1e-9)


def measure(seconds: float, monitors: Callable[[], list[Any]], **build: Any) -> float:
    """Emulated seconds per wall second for one run of ``seconds`` virtual seconds."""
    return timed(seconds, monitors, **build)[0]


def camera_figures(seconds: float, runs: int = 3) -> dict[str, tuple[float, float]]:
    """Median (wall, CPU) real-time factors of the seed build, camera on and camera off; the
    runs alternate so that a change in the machine's load hits both alike."""
    got: dict[str, list[tuple[float, float]]] = {"camera on": [], "camera off": []}
    for _ in range(runs):
        got["camera on"].append(timed(seconds, lambda: []))
        got["camera off"].append(timed(seconds, lambda: [], scenario=camera_off()))
    return {name: (statistics.median(w for w, _ in rs), statistics.median(c for _, c in rs))
            for name, rs in got.items()}


def task_shares(seconds: float, **build: Any) -> tuple[float, dict[str, float]]:
    """CPU seconds of one run and, per task name, the CPU seconds spent in its greenlet."""
    import greenlet

    robot = build_robot(monitors=[], **build)
    spent: dict[Any, float] = {}
    last = [time.process_time(), None]

    def trace(event: str, args: Any) -> None:
        if event in ("switch", "throw"):
            now = time.process_time()
            spent[last[1]] = spent.get(last[1], 0.0) + now - last[0]
            last[0], last[1] = now, args[1]

    c0 = time.process_time()
    old = greenlet.settrace(trace)
    try:
        robot.run(until_ms=seconds * 1000)
    finally:
        greenlet.settrace(old)
    total = time.process_time() - c0
    names = {t.glet: t.name for t in robot.kernel.tasks if getattr(t, "glet", None) is not None}
    robot.close()
    out: dict[str, float] = {}
    for g, cpu in spent.items():
        name = names.get(g, "scheduler")
        out[name] = out.get(name, 0.0) + cpu
    return total, dict(sorted(out.items(), key=lambda kv: -kv[1]))


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    seconds = float(argv[0]) if argv else default_scenario().duration_ms / 1000
    runs = int(argv[1]) if len(argv) > 1 else 3
    if seconds <= 0 or runs < 1:
        print("usage: robot_bench [SECONDS > 0] [RUNS >= 1]", file=sys.stderr)
        return 2
    from emu.trace import Recorder

    cam = camera_figures(seconds, runs)
    print(f"default scenario, seed profile, {seconds:g} s virtual per run (boot included), "
          f"median of {runs}:")
    for name, (wall, cpu) in cam.items():
        print(f"  {name:20s} {wall:7.1f}x real time ({cpu:.1f}x per CPU second)")
    (w_on, c_on), (w_off, c_off) = cam["camera on"], cam["camera off"]
    print(f"  the camera costs {w_off / w_on:.2f}x the wall time of camera off "
          f"({c_off / c_on:.2f}x in CPU time)")
    total, shares = task_shares(seconds)
    print("host CPU time by task, seed with the camera on (one run, greenlet switch trace):")
    for name, cpu in list(shares.items())[:9]:
        print(f"  {name:20s} {cpu:6.2f} s {100 * cpu / total:5.1f} %")
    rows = (("tracing off", lambda: []),
            ("run summary monitor", lambda: [RunSummary()]),
            ("trace recorder on", lambda: [Recorder()]))
    best = {name: max(measure(seconds, mk) for _ in range(2)) for name, mk in rows}
    print("monitors (seed, camera on), best of 2:")
    for name, rtf in best.items():
        print(f"  {name:20s} {rtf:7.1f}x real time")
    off = best["tracing off"]
    print(f"  recording cost: {off / best['trace recorder on']:.2f}x the wall time of tracing off")
    rtf = max(measure(seconds, lambda: [], profile="shipped") for _ in range(2))
    print(f"  {'shipped, camera on':20s} {rtf:7.1f}x real time ({off / rtf:.2f}x the wall time "
          f"of seed with the camera on)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
