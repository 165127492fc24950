"""Failures are reports: crashes, API misuse, deadlock, livelock."""

import pytest

from emu import Kernel
from emu.freertos import (
    pdFAIL,
    pdFALSE,
    pdTRUE,
    portENTER_CRITICAL,
    portMAX_DELAY,
    portMUX_INITIALIZER_UNLOCKED,
    vSemaphoreDelete,
    vTaskDelay,
    vTaskDelete,
    vTaskSuspendAll,
    xQueueCreate,
    xQueueOverwrite,
    xSemaphoreCreateBinary,
    xSemaphoreCreateMutex,
    xSemaphoreCreateRecursiveMutex,
    xSemaphoreGetMutexHolder,
    xSemaphoreGive,
    xSemaphoreGiveFromISR,
    xSemaphoreGiveRecursive,
    xSemaphoreTake,
    xSemaphoreTakeFromISR,
    xSemaphoreTakeRecursive,
    xTaskCreatePinnedToCore,
)
from emu.kernel import current_kernel

from .conftest import run


def only_failure(k):
    fails = [f for f in k.findings if f.severity == "failure"]
    assert len(fails) == 1, k.findings
    return fails[0]


def test_exception_in_task_is_a_guru_meditation_report():
    def app_main():
        def bad(_):
            vTaskDelay(3)
            raise ZeroDivisionError("oops")
        xTaskCreatePinnedToCore(bad, "badtask", 2048, None, 4, None, 1)
        vTaskDelete(None)

    k = run(app_main)
    f = only_failure(k)
    assert f.kind == "crash" and f.task == "badtask" and f.core == 1
    assert f.time_ns == 3_000_000
    assert "Guru Meditation Error: Core 1" in f.message and "ZeroDivisionError" in f.message
    assert "in bad" in f.data["traceback"]
    assert k.now_ns == 3_000_000  # the run ended at the failure


def misuse(body, **kw):
    def app_main():
        def t(_):
            body()
            vTaskDelete(None)
        xTaskCreatePinnedToCore(t, "user", 2048, None, 3, None, 0)
        vTaskDelete(None)
    k = run(app_main, **kw)
    f = only_failure(k)
    assert f.kind == "misuse"
    assert "task 'user' core 0" in f.message
    return f.message


def test_blocking_inside_critical_section():
    def body():
        mux = portMUX_INITIALIZER_UNLOCKED()
        portENTER_CRITICAL(mux)
        vTaskDelay(1)
    assert "blocking call inside a critical section" in misuse(body)


def test_blocking_with_scheduler_suspended():
    def body():
        vTaskSuspendAll()
        xSemaphoreTake(xSemaphoreCreateBinary(), 5)
    assert "scheduler suspended" in misuse(body)


def test_blocking_in_isr():
    def body():
        s = xSemaphoreCreateBinary()
        k = current_kernel()
        k.raise_interrupt(0, lambda: xSemaphoreTake(s, 10))
        vTaskDelay(1)
    k = Kernel()

    def app_main():
        def t(_):
            body()
            vTaskDelete(None)
        xTaskCreatePinnedToCore(t, "user", 2048, None, 3, None, 0)
        vTaskDelete(None)
    k.run(app_main, until_ms=10)
    f = only_failure(k)
    assert "ISR" in f.message


def test_giving_a_mutex_nobody_holds_returns_pdfalse_and_runs_on():
    """xQueueGenericSend finds the mutex's queue full: errQUEUE_FULL, no assert."""
    out = []

    def app_main():
        m = xSemaphoreCreateMutex()
        out.append(xSemaphoreGive(m))
        out.append(xSemaphoreTake(m, 0))  # still available: the failed give changed nothing
        out.append(xSemaphoreGive(m))
        vTaskDelete(None)

    k = run(app_main)
    assert out == [pdFALSE, pdTRUE, pdTRUE]
    (f,) = k.findings
    assert f.kind == "misuse" and f.severity == "warning" and "held by nobody" in f.message


def test_giving_a_recursive_mutex_one_does_not_hold_returns_pdfail():
    """xQueueGiveMutexRecursive checks the holder and returns pdFAIL (no assert)."""
    out = []

    def app_main():
        m = xSemaphoreCreateRecursiveMutex()
        out.append(xSemaphoreGiveRecursive(m))  # nobody holds it

        def other(_):
            out.append(xSemaphoreGiveRecursive(m))  # main holds it
            vTaskDelete(None)
        xSemaphoreTakeRecursive(m, 0)
        xTaskCreatePinnedToCore(other, "other", 2048, None, 5, None, 0)
        out.append(xSemaphoreGiveRecursive(m))
        vTaskDelete(None)

    k = run(app_main)
    assert out == [pdFAIL, pdFAIL, pdTRUE]
    assert [f.severity for f in k.findings] == ["warning", "warning"]
    assert "held by main" in k.findings[1].message


def test_giving_a_mutex_another_task_holds_panics():
    """ESP-IDF's xTaskPriorityDisinherit asserts the holder is the caller."""
    def app_main():
        m = xSemaphoreCreateMutex()

        def other(_):
            xSemaphoreGive(m)
            vTaskDelete(None)
        xSemaphoreTake(m, 0)
        xTaskCreatePinnedToCore(other, "other", 2048, None, 5, None, 0)
        vTaskDelay(5)
        vTaskDelete(None)

    f = only_failure(run(app_main))
    assert f.kind == "misuse" and f.task == "other" and "held by main" in f.message


def test_mutex_from_isr():
    """FreeRTOS: an ISR take leaves no holder; xQueueGiveFromISR asserts only that a mutex has
    no holder: the first give returns pdTRUE, the second pdFALSE (full), then a task takes it."""
    k = Kernel()
    out = []

    def app_main():
        m = xSemaphoreCreateMutex()

        def isr():
            out.append(("take", xSemaphoreTakeFromISR(m), xSemaphoreGetMutexHolder(m)))
            out.append(("give", xSemaphoreGiveFromISR(m)))
            out.append(("give", xSemaphoreGiveFromISR(m)))
        current_kernel().raise_interrupt(0, isr)
        vTaskDelay(1)
        out.append(("task take", xSemaphoreTake(m, 0), xSemaphoreGetMutexHolder(m).name))
        vTaskDelete(None)
    k.run(app_main, until_ms=10)
    assert not k.findings
    assert out == [("take", pdTRUE, None), ("give", pdTRUE), ("give", pdFALSE),
                   ("task take", pdTRUE, "main")]


def test_mutex_given_from_isr_while_a_task_holds_it_panics():
    """xQueueGiveFromISR: configASSERT(!(mutex && xMutexHolder != NULL))."""
    k = Kernel()

    def app_main():
        m = xSemaphoreCreateMutex()
        xSemaphoreTake(m, 0)
        current_kernel().raise_interrupt(0, lambda: xSemaphoreGiveFromISR(m))
        vTaskDelay(1)
        vTaskDelete(None)
    k.run(app_main, until_ms=10)
    f = only_failure(k)
    assert f.kind == "misuse" and "held by task 'main'" in f.message


def test_use_of_deleted_semaphore():
    def body():
        s = xSemaphoreCreateBinary()
        vSemaphoreDelete(s)
        xSemaphoreGive(s)
    assert "use of deleted binary" in misuse(body)


def test_overwrite_on_long_queue():
    def body():
        xQueueOverwrite(xQueueCreate(2, 0), 1)
    assert "only length-1 queues" in misuse(body)


@pytest.mark.parametrize("prio,core,text", [(25, 0, "priority 25 out of range"),
                                            (3, 2, "core id 2 out of range")])
def test_priority_or_core_out_of_range(prio, core, text):
    def body():
        xTaskCreatePinnedToCore(lambda _: None, "x", 1024, None, prio, None, core)
    assert text in misuse(body)


def test_task_returning_aborts_like_esp_idf():
    def app_main():
        xTaskCreatePinnedToCore(lambda _: None, "ret", 1024, None, 3, None, 0)
        vTaskDelay(10)
        vTaskDelete(None)
    f = only_failure(run(app_main))
    assert "should not return" in f.message


def test_deadlock_reports_who_waits_on_what():
    def app_main():
        a = xSemaphoreCreateMutex()
        b = xSemaphoreCreateMutex()

        def t1(_):
            xSemaphoreTake(a, portMAX_DELAY)
            vTaskDelay(1)
            xSemaphoreTake(b, portMAX_DELAY)

        def t2(_):
            xSemaphoreTake(b, portMAX_DELAY)
            vTaskDelay(1)
            xSemaphoreTake(a, portMAX_DELAY)
        xTaskCreatePinnedToCore(t1, "t1", 2048, None, 3, None, 0)
        xTaskCreatePinnedToCore(t2, "t2", 2048, None, 3, None, 1)
        vTaskDelete(None)

    k = run(app_main, until_ms=None)
    f = only_failure(k)
    assert f.kind == "deadlock" and f.time_ns == 1_000_000
    assert "'t1' waits forever (take) on mutex" in f.message
    assert "'t2' waits forever (take) on mutex" in f.message


def test_livelock_busy_loop_without_time_is_reported():
    def app():
        s = xSemaphoreCreateBinary()

        def spin(_):
            while True:
                xSemaphoreGive(s)  # a poll loop that never lets time pass
        xTaskCreatePinnedToCore(spin, "spin", 1024, None, 3, None, 0)
        vTaskDelete(None)

    k = Kernel(livelock_limit=1000)
    k.run(app, until_ms=5)
    f = only_failure(k)
    assert f.kind == "livelock" and f.task == "spin"


def test_misuse_error_can_be_caught_by_port_code():
    out = []

    def app_main():
        from emu.errors import FreeRTOSError
        try:
            xSemaphoreGive(xSemaphoreCreateRecursiveMutex())
        except FreeRTOSError as e:
            out.append(str(e))
        vTaskDelete(None)

    k = run(app_main)
    assert not k.findings and "xSemaphoreGive on recursive_mutex" in out[0]
