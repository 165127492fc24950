"""Software timers as FreeRTOS runs them: "Tmr Svc" exists from the scheduler's start, every
timer API call is a command on its queue (configTIMER_QUEUE_LENGTH, the caller's block time),
processed when the service task runs at its priority."""

from __future__ import annotations

import pytest

from emu import Kernel
from emu.freertos import (
    cpu_us,
    pdFAIL,
    pdFALSE,
    pdPASS,
    pdTRUE,
    pvTimerGetTimerID,
    tskNO_AFFINITY,
    uxTaskGetNumberOfTasks,
    uxTaskPriorityGet,
    uxTimerGetReloadMode,
    vTaskDelay,
    vTaskDelete,
    vTaskPrioritySet,
    vTimerSetReloadMode,
    vTimerSetTimerID,
    xTaskCreatePinnedToCore,
    xTaskGetCoreID,
    xTaskGetTickCount,
    xTimerChangePeriodFromISR,
    xTimerCreate,
    xTimerCreateStatic,
    xTimerDelete,
    xTimerGetExpiryTime,
    xTimerGetPeriod,
    xTimerGetTimerDaemonTaskHandle,
    xTimerIsTimerActive,
    xTimerPendFunctionCall,
    xTimerStart,
    xTimerStartFromISR,
    xTimerStop,
    xTimerStopFromISR,
)
from emu.kernel import current_kernel

from .conftest import run


def now() -> int:
    return current_kernel().now_ns


def hog(ms: float):
    """A task body that keeps its core busy for ``ms`` and then deletes itself."""
    def body(_: object) -> None:
        cpu_us(ms * 1000)
        vTaskDelete(None)
    return body


def test_timer_service_task_exists_from_scheduler_start() -> None:
    seen: list = []

    def app_main() -> None:
        svc = xTimerGetTimerDaemonTaskHandle()
        seen.append((svc.name, uxTaskPriorityGet(svc), xTaskGetCoreID(svc),
                     uxTaskGetNumberOfTasks()))
        vTaskDelete(None)

    k = run(app_main, until_ms=5)
    assert seen == [("Tmr Svc", 1, tskNO_AFFINITY, 4)]  # IDLE0, IDLE1, main, Tmr Svc
    assert not k.findings and k.ended  # the service task does not keep the run alive


def test_start_takes_effect_when_the_service_runs_period_from_the_call() -> None:
    """A priority-5 task starts a 3-tick timer at 1 ms while both cores are busy: the timer is
    not active until "Tmr Svc" runs (when the caller blocks at 3 ms), and it expires at tick
    1 + 3 = 4, counted from the call (the caller, woken on the same tick, runs first)."""
    log: list[tuple] = []

    def app_main() -> None:
        tmr = xTimerCreate("t", 3, pdFALSE, None, lambda t: log.append(("fired", now())))

        def starter(_: object) -> None:
            vTaskDelay(1)
            log.append(("start", xTimerStart(tmr, 0), xTimerIsTimerActive(tmr)))
            cpu_us(2000)
            log.append(("busy done", now(), xTimerIsTimerActive(tmr)))
            vTaskDelay(1)
            log.append(("after service", now(), xTimerIsTimerActive(tmr),
                        xTimerGetExpiryTime(tmr)))
            vTaskDelay(5)
            log.append(("one-shot over", xTimerIsTimerActive(tmr)))
            vTaskDelete(None)

        xTaskCreatePinnedToCore(hog(10), "hog1", 2048, None, 3, None, 1)
        xTaskCreatePinnedToCore(starter, "starter", 2048, None, 5, None, 0)
        vTaskDelete(None)

    k = run(app_main, until_ms=20)
    assert not k.findings
    assert log == [("start", pdPASS, pdFALSE), ("busy done", 3_000_000, pdFALSE),
                   ("after service", 4_000_000, pdTRUE, 4), ("fired", 4_000_000),
                   ("one-shot over", pdFALSE)]


def test_a_start_processed_after_its_period_runs_the_callback_at_once_then_reloads() -> None:
    """The command waits 5 ticks for the service (period 3): the expiry (tick 4) has passed,
    so the callback runs when the command is processed at 6 ms, and the auto-reload timer is
    re-armed from its expiry: 7 ms, 10 ms."""
    fired: list[int] = []

    def app_main() -> None:
        tmr = xTimerCreate("t", 3, pdTRUE, None, lambda t: fired.append(now()))

        def starter(_: object) -> None:
            vTaskDelay(1)
            xTimerStart(tmr, 0)
            cpu_us(5000)
            vTaskDelay(6)
            xTimerStop(tmr, 0)
            vTaskDelete(None)

        xTaskCreatePinnedToCore(hog(20), "hog1", 2048, None, 3, None, 1)
        xTaskCreatePinnedToCore(starter, "starter", 2048, None, 5, None, 0)
        vTaskDelete(None)

    k = run(app_main, until_ms=30)
    assert not k.findings
    assert fired == [6_000_000, 7_000_000, 10_000_000]


def test_full_command_queue_fails_and_a_block_time_waits_for_the_service() -> None:
    """With "Tmr Svc" unable to run, 10 commands (configTIMER_QUEUE_LENGTH) fit, the 11th
    fails at once with no block time; with a block time the caller waits, its core runs the
    service, whose first receive frees a slot and readies the caller again."""
    log: list = []

    def app_main() -> None:
        tmr = xTimerCreate("t", 50, pdFALSE, None, lambda t: None)

        def sender(_: object) -> None:
            vTaskDelay(1)
            log.append([xTimerStart(tmr, 0) for _ in range(11)])
            log.append(("blocking send", xTimerStart(tmr, 5), now()))
            vTaskDelete(None)

        xTaskCreatePinnedToCore(hog(10), "hog1", 2048, None, 3, None, 1)
        xTaskCreatePinnedToCore(sender, "sender", 2048, None, 5, None, 0)
        vTaskDelete(None)

    k = run(app_main, until_ms=20)
    assert not k.findings
    assert log == [[pdPASS] * 10 + [pdFAIL], ("blocking send", pdPASS, 1_000_000)]


def test_queue_length_follows_the_freertos_config() -> None:
    out: list = []

    def app_main() -> None:
        tmr = xTimerCreate("t", 50, pdFALSE, None, lambda t: None)

        def sender(_: object) -> None:
            vTaskDelay(1)
            out.extend(xTimerStart(tmr, 0) for _ in range(3))
            vTaskDelete(None)

        xTaskCreatePinnedToCore(hog(10), "hog1", 2048, None, 3, None, 1)
        xTaskCreatePinnedToCore(sender, "sender", 2048, None, 5, None, 0)
        vTaskDelete(None)

    Kernel(freertos_config={"configTIMER_QUEUE_LENGTH": 2}).run(app_main, until_ms=5)
    assert out == [pdPASS, pdPASS, pdFAIL]


def test_bad_freertos_config_is_a_clear_error() -> None:
    with pytest.raises(ValueError, match="configTIMER_QUEUE_LENGTHS"):
        Kernel(freertos_config={"configTIMER_QUEUE_LENGTHS": 3})
    with pytest.raises(ValueError, match="out of range 1..32"):
        Kernel(freertos_config={"configTASK_NOTIFICATION_ARRAY_ENTRIES": 33})


def test_from_isr_commands_and_the_woken_flag() -> None:
    """An ISR on idle core 0 starts a 2-tick one-shot at 1.5 ms: the service is woken (it may
    run there: pxHigherPriorityTaskWoken), expiry at tick 1 + 2; the period changed from an
    ISR restarts it from the tick the service processes it; a stop from an ISR stops it."""
    log: list = []

    def app_main() -> None:
        tmr = xTimerCreate("t", 2, pdFALSE, None, lambda t: log.append(("fired", now())))
        k = current_kernel()

        def start_isr() -> None:
            woken = [pdFALSE]
            log.append(("start", xTimerStartFromISR(tmr, woken), woken[0]))

        def change_isr() -> None:
            log.append(("change", xTimerChangePeriodFromISR(tmr, 4, None)))

        def stop_isr() -> None:
            log.append(("stop", xTimerStopFromISR(tmr, None)))

        k.raise_interrupt(0, start_isr, at_ns=1_500_000)
        k.raise_interrupt(0, change_isr, at_ns=5_200_000)
        k.raise_interrupt(0, stop_isr, at_ns=7_000_000)
        vTaskDelay(15)
        log.append(("period", xTimerGetPeriod(tmr), xTimerIsTimerActive(tmr)))
        vTaskDelete(None)

    k = run(app_main, until_ms=20)
    assert not k.findings
    assert log == [("start", pdPASS, pdTRUE), ("fired", 3_000_000), ("change", pdPASS),
                   ("stop", pdPASS), ("period", 4, pdFALSE)]


def test_reload_mode_and_timer_id_change_at_once() -> None:
    log: list = []

    def app_main() -> None:
        def cb(t: object) -> None:
            log.append((pvTimerGetTimerID(t), now()))
        tmr = xTimerCreateStatic("t", 2, pdFALSE, "first", cb, bytearray(64))
        log.append(("mode", uxTimerGetReloadMode(tmr)))
        vTimerSetReloadMode(tmr, pdTRUE)
        log.append(("mode", uxTimerGetReloadMode(tmr)))
        xTimerStart(tmr, 0)
        vTaskDelay(3)
        vTimerSetTimerID(tmr, "second")
        vTaskDelay(2)
        xTimerDelete(tmr, 0)
        vTaskDelay(5)
        vTaskDelete(None)

    k = run(app_main, until_ms=20)
    assert not k.findings
    assert log == [("mode", 0), ("mode", 1), ("first", 2_000_000), ("second", 4_000_000)]


def test_timer_and_delay_due_on_the_same_tick_run_by_priority_then_block_order() -> None:
    """Core 1 is busy, so core 0 runs both "Tmr Svc" (priority 1) and a delayed task at the
    5 ms tick: a priority-2 task runs first and the callback after it; at equal priority the
    one that entered the delayed list first (here the service, which blocked before the task
    delayed) runs first."""
    def program(prio: int, log: list):
        def app_main() -> None:
            tmr = xTimerCreate("t", 5, pdFALSE, None, lambda t: log.append(("callback", now())))

            def delayed(_: object) -> None:
                vTaskDelay(1)  # the service has processed the start meanwhile
                vTaskDelay(4)
                log.append(("task", now()))
                cpu_us(100)
                vTaskDelete(None)

            xTaskCreatePinnedToCore(hog(20), "hog1", 2048, None, 3, None, 1)
            xTimerStart(tmr, 0)
            xTaskCreatePinnedToCore(delayed, "delayed", 2048, None, prio, None, 0)
            vTaskDelete(None)
        return app_main

    high: list = []
    run(program(2, high), until_ms=10)
    assert high == [("task", 5_000_000), ("callback", 5_100_000)]
    equal: list = []
    run(program(1, equal), until_ms=10)
    assert equal == [("callback", 5_000_000), ("task", 5_000_000)]


def test_timers_due_on_the_same_tick_run_in_start_order() -> None:
    log: list = []

    def app_main() -> None:
        a = xTimerCreate("a", 4, pdFALSE, None, lambda t: log.append((t.name, now())))
        b = xTimerCreate("b", 2, pdFALSE, None, lambda t: log.append((t.name, now())))
        xTimerStart(a, 0)
        vTaskDelay(2)
        xTimerStart(b, 0)  # also due at tick 4, started later
        vTaskDelay(5)
        vTaskDelete(None)

    run(app_main, until_ms=10)
    assert log == [("a", 4_000_000), ("b", 4_000_000)]


def test_pended_function_call_runs_in_the_service_task_at_its_priority() -> None:
    """xTimerPendFunctionCall from a priority-5 task: the function runs only when the caller
    lets "Tmr Svc" (priority 1) run, in that task."""
    log: list = []

    def app_main() -> None:
        vTaskPrioritySet(None, 5)

        def fn(p1: object, p2: int) -> None:
            log.append(("fn", p1, p2, current_kernel().current_task.name, xTaskGetTickCount()))

        xTaskCreatePinnedToCore(hog(5), "hog1", 2048, None, 3, None, 1)
        log.append(("pend", xTimerPendFunctionCall(fn, "p", 7, 0)))
        cpu_us(2000)
        log.append(("caller blocks", now()))
        vTaskDelay(1)
        vTaskDelete(None)

    run(app_main, until_ms=10)
    assert log == [("pend", pdPASS), ("caller blocks", 2_000_000), ("fn", "p", 7, "Tmr Svc", 2)]
