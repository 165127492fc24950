"""Kernel hand-off benchmark: two tasks passing a binary semaphore, against SimPy Store put/get.

Prints hand-offs per second of wall time for both in the same run, and their ratio.
``python -m bench.kernel_bench [N]``
"""

from __future__ import annotations

import sys
import time

from emu import Kernel
from emu.freertos import (
    portMAX_DELAY,
    vTaskDelete,
    xSemaphoreCreateBinary,
    xSemaphoreGive,
    xSemaphoreTake,
    xTaskCreatePinnedToCore,
)


def emu_handoffs(n: int, monitors: tuple = ()) -> float:
    """Hand-offs per second: ping (core 0) and pong (core 1) alternate through two semaphores."""

    def app_main() -> None:
        a = xSemaphoreCreateBinary()
        b = xSemaphoreCreateBinary()

        def ping(_):
            for _ in range(n):
                xSemaphoreTake(a, portMAX_DELAY)
                xSemaphoreGive(b)
            vTaskDelete(None)

        def pong(_):
            for _ in range(n):
                xSemaphoreGive(a)
                xSemaphoreTake(b, portMAX_DELAY)
            vTaskDelete(None)
        xTaskCreatePinnedToCore(ping, "ping", 2048, None, 5, None, 0)
        xTaskCreatePinnedToCore(pong, "pong", 2048, None, 5, None, 1)
        vTaskDelete(None)

    k = Kernel(monitors=monitors, livelock_limit=1 << 40)  # zero-cost hand-offs at one instant
    t0 = time.perf_counter()
    k.run(app_main)
    dt = time.perf_counter() - t0
    assert not k.findings, k.findings
    return 2 * n / dt


def simpy_handoffs(n: int) -> float:
    """The same ping-pong as two SimPy processes over two Stores (put/get)."""
    import simpy

    env = simpy.Environment()
    a = simpy.Store(env, capacity=1)
    b = simpy.Store(env, capacity=1)

    def ping():
        for _ in range(n):
            yield a.get()
            yield b.put(1)

    def pong():
        for _ in range(n):
            yield a.put(1)
            yield b.get()
    env.process(ping())
    env.process(pong())
    t0 = time.perf_counter()
    env.run()
    return 2 * n / (time.perf_counter() - t0)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    n = int(argv[0]) if argv else 50_000
    best_emu = max(emu_handoffs(n) for _ in range(3))
    best_simpy = max(simpy_handoffs(n) for _ in range(3))
    print(f"kernel semaphore hand-offs: {best_emu:12,.0f} /s (tracing off)")
    print(f"SimPy Store put/get:        {best_simpy:12,.0f} /s")
    print(f"ratio emu/SimPy:            {best_emu / best_simpy:12.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
