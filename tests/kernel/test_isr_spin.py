"""portENTER_CRITICAL_ISR on a portMUX the other core holds spins, as on the chip: the ISR
goes on when the mux is released, its core runs nothing else meanwhile (the interrupted task
is delayed by the spin), and the spin time is counted."""

from __future__ import annotations

from emu import Kernel
from emu.detectors import default_detectors
from emu.freertos import (
    cpu_us,
    portENTER_CRITICAL,
    portENTER_CRITICAL_ISR,
    portEXIT_CRITICAL,
    portEXIT_CRITICAL_ISR,
    portMUX_INITIALIZER_UNLOCKED,
    vTaskDelay,
    vTaskDelete,
    vTaskPrioritySet,
    xTaskCreatePinnedToCore,
)
from emu.kernel import current_kernel
from emu.shared import Shared


def _program(log: list[tuple], from_task: bool = False):
    def app_main() -> None:
        vTaskPrioritySet(None, 20)
        k = current_kernel()
        mux = portMUX_INITIALIZER_UNLOCKED()
        shared = Shared("counter", 0)

        def isr() -> None:
            log.append(("isr enters", k.now_ns))
            portENTER_CRITICAL_ISR(mux)
            log.append(("isr has mux", k.now_ns, shared.get()))
            shared.set(shared.get() + 1)
            portEXIT_CRITICAL_ISR(mux)

        def holder(_: object) -> None:  # core 1: holds the mux from 1.00 to 1.10 ms
            vTaskDelay(1)
            portENTER_CRITICAL(mux)
            shared.set(shared.get() + 10)
            cpu_us(100)
            portEXIT_CRITICAL(mux)
            log.append(("holder released", k.now_ns))
            vTaskDelete(None)

        def worker(_: object) -> None:  # core 0: busy when the interrupt comes at 1.02 ms
            vTaskDelay(1)
            k.raise_interrupt(0, isr, at_ns=k.now_ns + 20_000, name="gpio")
            cpu_us(1000)
            log.append(("worker done", k.now_ns))
            vTaskDelete(None)

        xTaskCreatePinnedToCore(holder, "holder", 2048, None, 5, None, 1)
        xTaskCreatePinnedToCore(worker, "worker", 2048, None, 5, None, 0)
        vTaskDelete(None)
    return app_main


def test_isr_spins_until_the_other_core_releases() -> None:
    log: list[tuple] = []
    k = Kernel(monitors=[default_detectors()])
    k.run(_program(log), until_ms=5)
    assert not k.findings, k.findings
    assert log == [("isr enters", 1_020_000), ("holder released", 1_100_000),
                   ("isr has mux", 1_100_000, 10), ("worker done", 2_080_000)]
    assert k.cores[0].spin_total_ns == 80_000  # counted as spin on the ISR's core


def test_a_pended_isr_released_by_a_task_spins_before_the_task_goes_on() -> None:
    """The interrupt comes while core 0's task is in its own critical section; the ISR runs as
    the task leaves it, spins on the mux core 1 holds, and the task resumes only after."""
    log: list[tuple] = []

    def app_main() -> None:
        vTaskPrioritySet(None, 20)
        k = current_kernel()
        mux, own = portMUX_INITIALIZER_UNLOCKED(), portMUX_INITIALIZER_UNLOCKED()

        def isr() -> None:
            log.append(("isr runs", k.now_ns))
            portENTER_CRITICAL_ISR(mux)
            log.append(("isr has mux", k.now_ns))
            portEXIT_CRITICAL_ISR(mux)

        def holder(_: object) -> None:
            vTaskDelay(1)
            portENTER_CRITICAL(mux)
            cpu_us(100)
            portEXIT_CRITICAL(mux)
            vTaskDelete(None)

        def worker(_: object) -> None:
            vTaskDelay(1)
            k.raise_interrupt(0, isr, at_ns=k.now_ns + 20_000, name="gpio")
            cpu_us(10)  # (core 0's tick wakes the holder first: a critical section holds it off)
            portENTER_CRITICAL(own)
            cpu_us(50)
            portEXIT_CRITICAL(own)  # the pended ISR runs here
            log.append(("worker goes on", k.now_ns))
            vTaskDelete(None)

        xTaskCreatePinnedToCore(holder, "holder", 2048, None, 5, None, 1)
        xTaskCreatePinnedToCore(worker, "worker", 2048, None, 5, None, 0)
        vTaskDelete(None)

    k = Kernel(monitors=[default_detectors()])
    k.run(app_main, until_ms=5)
    assert not k.findings, k.findings
    assert log == [("isr runs", 1_060_000), ("isr has mux", 1_100_000),
                   ("worker goes on", 1_100_000)]
