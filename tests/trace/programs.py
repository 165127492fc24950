"""Programs with designed timing for the trace tests (expected values are worked out by hand)."""

from __future__ import annotations

from emu.freertos import (
    cpu_us,
    pdMS_TO_TICKS,
    portENTER_CRITICAL,
    portEXIT_CRITICAL,
    portMAX_DELAY,
    portMUX_TYPE,
    vQueueAddToRegistry,
    vTaskDelay,
    vTaskDelete,
    vTaskPrioritySet,
    xQueueCreate,
    xQueueReceive,
    xQueueSend,
    xSemaphoreCreateBinary,
    xSemaphoreCreateMutex,
    xSemaphoreGive,
    xSemaphoreTake,
    xTaskCreatePinnedToCore,
    xTaskDelayUntil,
    xTaskGetTickCount,
)
from emu.kernel import current_kernel
from emu.trace import markers


def _park() -> None:
    """Stay blocked for the rest of the run (without looking deadlocked)."""
    while True:
        vTaskDelay(1000)


def periodic_with_interference() -> None:
    """"per" (prio 3, core 1): 1 ms of work every 5 ms with xTaskDelayUntil; "hi" (prio 5,
    core 1): 4.5 ms of work every 10 ms from t = 10 ms.

    Schedule: per runs [0,1] [5,6]; at 10 both release, hi runs [10,14.5], per [14.5,15.5] and
    overruns (wake tick 15 <= tick 15), so its next job (released at 15) runs [15.5,16.5]; the
    same every 10 ms. Until 39 ms: job starts 0 5 14.5 15.5 24.5 25.5 34.5 35.5; responses
    1 1 5.5 1.5 5.5 1.5 5.5 1.5 ms; 3 overruns (deadline misses).
    """
    def per(_: object) -> None:
        last = [xTaskGetTickCount()]
        while True:
            cpu_us(1000)
            xTaskDelayUntil(last, pdMS_TO_TICKS(5))

    def hi(_: object) -> None:
        last = [xTaskGetTickCount()]
        while True:
            xTaskDelayUntil(last, pdMS_TO_TICKS(10))
            cpu_us(4500)

    xTaskCreatePinnedToCore(per, "per", 4096, None, 3, None, 1)
    xTaskCreatePinnedToCore(hi, "hi", 4096, None, 5, None, 1)
    vTaskDelete(None)


def designed_load() -> None:
    """Core 0 busy 2.5 ms of every 10 ms (25 %), core 1 busy 3.7 ms of every 10 ms (37 %)."""
    def worker(arg: int) -> None:
        last = [xTaskGetTickCount()]
        while True:
            cpu_us(arg)
            xTaskDelayUntil(last, pdMS_TO_TICKS(10))

    vTaskPrioritySet(None, 10)  # both start at t = 0
    xTaskCreatePinnedToCore(worker, "w25", 4096, 2500, 2, None, 0)
    xTaskCreatePinnedToCore(worker, "w37", 4096, 3700, 2, None, 1)
    vTaskDelete(None)


def designed_locks() -> None:
    """A mutex: A holds it 3 ms from 0; B blocks on it at 1 ms, gets it at 3 ms (wait 2 ms)
    and holds it 0.5 ms; C tries at 1.5 ms with a 1-tick timeout and times out at 2 ms.
    A spinlock: D (core 0) holds it 200 µs from 5 ms; E (core 1) enters at 5.05 ms, spins
    150 µs and holds it 100 µs."""
    vTaskPrioritySet(None, 10)  # create every task at t = 0 before any of them runs
    m = xSemaphoreCreateMutex()
    vQueueAddToRegistry(m, "bus_lock")
    mux = portMUX_TYPE("state_mux")

    def a(_: object) -> None:
        xSemaphoreTake(m, portMAX_DELAY)
        cpu_us(3000)
        xSemaphoreGive(m)
        vTaskDelay(pdMS_TO_TICKS(5) - 3)  # wake at tick 5
        portENTER_CRITICAL(mux)
        cpu_us(200)
        portEXIT_CRITICAL(mux)
        _park()

    def b(_: object) -> None:
        vTaskDelay(1)
        xSemaphoreTake(m, portMAX_DELAY)
        cpu_us(500)
        xSemaphoreGive(m)
        _park()

    def c(_: object) -> None:
        cpu_us(1500)
        xSemaphoreTake(m, 1)
        _park()

    def e(_: object) -> None:
        vTaskDelay(5)
        cpu_us(50)
        portENTER_CRITICAL(mux)
        cpu_us(100)
        portEXIT_CRITICAL(mux)
        _park()

    xTaskCreatePinnedToCore(a, "A", 4096, None, 3, None, 0)
    xTaskCreatePinnedToCore(b, "B", 4096, None, 3, None, 1)
    xTaskCreatePinnedToCore(c, "C", 4096, None, 2, None, 1)
    xTaskCreatePinnedToCore(e, "E", 4096, None, 4, None, 1)
    vTaskDelete(None)


def small_known() -> None:
    """The round-trip program: a periodic task, a queue pair, a binary semaphore given from a
    task, I2C transactions, a signal and user markers.

    "ctl" (prio 4, core 1): every 2 ms a "step" range of 300 µs, sends its count to "q", gives
    "sem". "io" (prio 3, core 0): waits on "sem", does a 3-byte write of 100 µs on "i2c0" to 0x29
    and sets signal "led" to the count's parity; "rx" (prio 2, core 0) drains "q".
    """
    q = xQueueCreate(4, 0)
    vQueueAddToRegistry(q, "q")
    sem = xSemaphoreCreateBinary()
    vQueueAddToRegistry(sem, "sem")

    def ctl(_: object) -> None:
        last = [xTaskGetTickCount()]
        n = 0
        while True:
            with markers.span("step", n=n):
                cpu_us(300)
            n += 1
            markers.counter("steps", n)
            xQueueSend(q, n, 0)
            xSemaphoreGive(sem)
            xTaskDelayUntil(last, pdMS_TO_TICKS(2))

    def io(_: object) -> None:
        n = 0
        while True:
            xSemaphoreTake(sem, portMAX_DELAY)
            k = current_kernel()
            k.i2c_event("i2c0", 0x29, "w", 3, k.now_ns, 100_000, "ok")
            k.block_ns(100_000, "i2c", "i2c0")
            n += 1
            markers.signal("led", n % 2)
            markers.instant("io done", n=n)

    def rx(_: object) -> None:
        box = [0]
        while True:
            xQueueReceive(q, box, portMAX_DELAY)
            cpu_us(50)

    xTaskCreatePinnedToCore(ctl, "ctl", 4096, None, 4, None, 1)
    xTaskCreatePinnedToCore(io, "io", 4096, None, 3, None, 0)
    xTaskCreatePinnedToCore(rx, "rx", 4096, None, 2, None, 0)
    vTaskDelete(None)
