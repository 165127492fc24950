"""The trace recorder's cost: the same program run with recording off and on, in one process.

    .venv/bin/python bench/trace_bench.py [--until-ms 2000] [--repeat 5]

Prints, per workload, the wall-clock time of the kernel run (``k.run`` plus closing the
trace) with no monitor attached ("off"), and the ratios to it of: a no-op monitor taking the
recorder's events through the hook methods (what delivering them to any monitor costs; the
recorder itself has the kernel write its hottest records inline, without those calls), a
:class:`~emu.trace.Recorder` keeping the trace in memory, and one streaming it to a file (goal:
at most 1.5); the words recorded and the recording's absolute cost per word (memory minus
off); then the same in process CPU time, which also counts the recorder's compression thread.
Runs are interleaved and the best of ``--repeat`` is kept, which filters out noise from other
processes.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from collections.abc import Callable
from typing import Any

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from emu import Kernel  # noqa: E402
from emu.freertos import (  # noqa: E402
    cpu_us,
    pdMS_TO_TICKS,
    portMAX_DELAY,
    vTaskDelay,
    vTaskDelete,
    xQueueCreate,
    xQueueReceive,
    xQueueSend,
    xSemaphoreCreateMutex,
    xSemaphoreGive,
    xSemaphoreTake,
    xTaskCreate,
    xTaskCreatePinnedToCore,
    xTaskDelayUntil,
    xTaskGetTickCount,
)
from emu.hooks import Monitor  # noqa: E402
from emu.trace import Recorder  # noqa: E402
from emu.trace.demo import app_main as demo  # noqa: E402

GOAL = 1.5


class HooksOnly(Monitor):
    """Takes every hook the recorder takes and does nothing: the kernel's cost of delivering
    them, the floor under any recorder."""


for _name in ("on_start", "on_end", "task_create", "task_delete", "switch", "task_state",
              "io_wait", "api", "wake", "crit", "isr", "event", "finding"):
    setattr(HooksOnly, _name, lambda self, *a: None)


def api_dense() -> None:
    """Worst case: every few µs of virtual work is an RTOS call (mutex, queue, delay)."""
    m = xSemaphoreCreateMutex()
    q = xQueueCreate(4, 0)

    def periodic(_: object) -> None:
        last = [xTaskGetTickCount()]
        while True:
            cpu_us(100)
            xSemaphoreTake(m, portMAX_DELAY)
            cpu_us(50)
            xSemaphoreGive(m)
            xQueueSend(q, 1, 0)
            xTaskDelayUntil(last, pdMS_TO_TICKS(1))

    def other(_: object) -> None:
        box = [0]
        while True:
            xSemaphoreTake(m, portMAX_DELAY)
            cpu_us(30)
            xSemaphoreGive(m)
            xQueueReceive(q, box, 2)
            vTaskDelay(1)

    xTaskCreatePinnedToCore(periodic, "per", 4096, None, 3, None, 1)
    xTaskCreatePinnedToCore(other, "oth", 4096, None, 2, None, 0)
    xTaskCreate(other, "oth2", 4096, None, 2, None)
    vTaskDelete(None)


ROBOT = "robot"  # the assembled robot on its built-in scenario (when the tree has it)
WORKLOADS: dict[str, Callable[[], None] | None] = {ROBOT: None, "demo": demo,
                                                    "api-dense": api_dense}


def _robot_available() -> bool:
    try:
        import robot.assembly  # noqa: F401
    except ImportError:
        return False
    return True


def run_once(name: str, until_ms: float, mode: str, tmp: str) -> tuple[float, float, int]:
    """Wall and CPU seconds of one kernel run (recording "off", "memory" or "file") and the
    words recorded; building the robot is not timed, closing the trace is."""
    rec = None
    if mode == "memory":
        rec = Recorder()
    elif mode == "file":
        rec = Recorder(os.path.join(tmp, "bench.bbtrace"))
    monitors: list[Any] = [rec] if rec else [HooksOnly()] if mode == "hooks" else []
    robot = None
    if name == ROBOT:
        from robot.assembly import build_robot
        robot = build_robot(monitors=monitors)
    else:
        k = Kernel(seed=0, monitors=monitors)
    w0, c0 = time.perf_counter(), time.process_time()
    if robot is not None:
        robot.run(until_ms=until_ms)
    else:
        k.run(WORKLOADS[name], until_ms=until_ms)
    if rec is not None:
        rec.close()
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    if robot is not None:
        robot.close()
    else:
        k.close()
    return wall, cpu, rec.n_words if rec else 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--until-ms", type=float, default=2000.0)
    p.add_argument("--repeat", type=int, default=5)
    p.add_argument("--check", action="store_true", help="exit 1 if a ratio exceeds the goal")
    args = p.parse_args(argv)
    modes = ("off", "hooks", "memory", "file")
    over = False
    print(f"recording cost, best of {args.repeat}, {args.until_ms:g} ms of virtual time each "
          f"(hooks: the recorder's events delivered to a no-op monitor's hook methods)")
    print(f"{'workload':10} {'clock':5} {'off s':>7} {'hooks/off':>9} {'memory/off':>10} "
          f"{'file/off':>9} {'words':>8} {'ns/word':>7}")
    with tempfile.TemporaryDirectory() as tmp:
        for name in WORKLOADS:
            if name == ROBOT and not _robot_available():
                continue
            best = {(m, c): float("inf") for m in modes for c in (0, 1)}
            words = 0
            for _ in range(args.repeat):
                for m in modes:
                    wall, cpu, w = run_once(name, args.until_ms, m, tmp)
                    best[m, 0] = min(best[m, 0], wall)
                    best[m, 1] = min(best[m, 1], cpu)
                    words = max(words, w)
            for c, clock in ((0, "wall"), (1, "cpu")):
                r_hooks = best["hooks", c] / best["off", c]
                r_mem = best["memory", c] / best["off", c]
                r_file = best["file", c] / best["off", c]
                if c == 0:
                    over |= max(r_mem, r_file) > GOAL
                per_word = (best["memory", c] - best["off", c]) / words * 1e9 if words else 0.0
                print(f"{name:10} {clock:5} {best['off', c]:7.3f} {r_hooks:8.2f}x {r_mem:9.2f}x "
                      f"{r_file:8.2f}x {words:8d} {per_word:7.0f}")
    print(f"goal: recording on costs at most {GOAL}x off (wall clock) -> "
          f"{'OVER' if over else 'ok'}")
    return 1 if over and args.check else 0


if __name__ == "__main__":
    sys.exit(main())
