"""The rest of ESP-IDF's FreeRTOS API surface: xTaskAbortDelay, the FromISR queries, task
counts and scheduler state, affinity queries, static creation, indexed notifications."""

from __future__ import annotations

import pytest

from emu import Kernel
from emu.freertos import (
    eIncrement,
    eSetBits,
    eSetValueWithoutOverwrite,
    pdFAIL,
    pdFALSE,
    pdPASS,
    pdTRUE,
    portMAX_DELAY,
    taskSCHEDULER_RUNNING,
    taskSCHEDULER_SUSPENDED,
    tskNO_AFFINITY,
    ulTaskNotifyTake,
    ulTaskNotifyTakeIndexed,
    ulTaskNotifyValueClearIndexed,
    uxTaskGetNumberOfTasks,
    uxTaskPriorityGet,
    vTaskDelay,
    vTaskDelete,
    vTaskPrioritySet,
    vTaskSuspendAll,
    xEventGroupClearBitsFromISR,
    xEventGroupCreateStatic,
    xEventGroupGetBits,
    xEventGroupGetBitsFromISR,
    xEventGroupSetBitsFromISR,
    xEventGroupWaitBits,
    xMessageBufferCreateStatic,
    xQueueCreateStatic,
    xQueueReceive,
    xQueueSend,
    xSemaphoreCreateBinaryStatic,
    xSemaphoreCreateCountingStatic,
    xSemaphoreCreateMutexStatic,
    xSemaphoreCreateRecursiveMutexStatic,
    xSemaphoreGive,
    xSemaphoreTake,
    xStreamBufferCreateStatic,
    xTaskAbortDelay,
    xTaskCreate,
    xTaskCreatePinnedToCore,
    xTaskCreateStatic,
    xTaskGetAffinity,
    xTaskGetCoreID,
    xTaskGetSchedulerState,
    xTaskNotifyAndQuery,
    xTaskNotifyAndQueryFromISR,
    xTaskNotifyGiveIndexed,
    xTaskNotifyIndexed,
    xTaskNotifyIndexedFromISR,
    xTaskNotifyStateClearIndexed,
    xTaskNotifyWaitIndexed,
    xTaskResumeAll,
)
from emu.kernel import current_kernel

from .conftest import run


def now() -> int:
    return current_kernel().now_ns


def test_abort_delay_ends_a_delay_and_a_wait_as_a_timeout() -> None:
    """xTaskAbortDelay wakes a delayed task at once and makes a blocked take and receive
    return failure (not retry); a task not blocked gives pdFAIL; a higher-priority task
    aborted runs before the call returns."""
    log: list = []

    def app_main() -> None:
        s = xSemaphoreCreateBinaryStatic(bytearray(80))
        q = xQueueCreateStatic(1, 4, bytearray(4), bytearray(80))
        handles: list = [None]
        h_taker: list = [None]
        h_rx: list = [None]

        def sleeper(_: object) -> None:
            vTaskDelay(100)
            log.append(("sleeper", now()))
            vTaskDelete(None)

        def taker(_: object) -> None:
            log.append(("taker", xSemaphoreTake(s, portMAX_DELAY), now()))
            vTaskDelete(None)

        def rx(_: object) -> None:
            log.append(("rx", xQueueReceive(q, [None], 50), now()))
            vTaskDelete(None)

        vTaskPrioritySet(None, 3)
        xTaskCreatePinnedToCore(sleeper, "sleeper", 2048, None, 5, handles, 0)
        xTaskCreatePinnedToCore(taker, "taker", 2048, None, 2, h_taker, 0)
        xTaskCreatePinnedToCore(rx, "rx", 2048, None, 2, h_rx, 1)
        vTaskDelay(1)
        log.append(("abort sleeper", xTaskAbortDelay(handles[0])))  # it preempts at once
        log.append(("abort taker", xTaskAbortDelay(h_taker[0])))
        log.append(("abort rx", xTaskAbortDelay(h_rx[0])))
        log.append(("abort self", xTaskAbortDelay(current_kernel().current_task)))
        vTaskDelay(1)
        vTaskDelete(None)

    k = run(app_main, until_ms=10)
    assert not k.findings
    assert [e for e in log if e[0] != "rx"] == [
        ("sleeper", 1_000_000), ("abort sleeper", pdPASS), ("abort taker", pdPASS),
        ("abort rx", pdPASS), ("abort self", pdFAIL), ("taker", pdFALSE, 1_000_000)]
    assert ("rx", pdFALSE, 1_000_000) in log


def test_abort_delay_of_a_mutex_taker_undoes_its_inheritance() -> None:
    out: list = []

    def app_main() -> None:
        m = xSemaphoreCreateMutexStatic(bytearray(80))
        handles: list = [None]
        xSemaphoreTake(m, 0)

        def high(_: object) -> None:
            out.append(("high", xSemaphoreTake(m, portMAX_DELAY)))
            vTaskDelete(None)

        xTaskCreatePinnedToCore(high, "high", 2048, None, 7, handles, 0)
        out.append(("inherited", uxTaskPriorityGet(None)))
        xTaskAbortDelay(handles[0])
        out.append(("after abort", uxTaskPriorityGet(None)))
        xSemaphoreGive(m)
        vTaskDelete(None)

    run(app_main, until_ms=5)
    assert out == [("inherited", 7), ("high", pdFALSE), ("after abort", 1)]


def test_task_count_scheduler_state_and_affinity() -> None:
    out: list = []

    def app_main() -> None:
        handles: list = [None]
        pinned: list = [None]
        out.append(("count", uxTaskGetNumberOfTasks()))
        xTaskCreate(lambda _: vTaskDelay(portMAX_DELAY), "free", 2048, None, 1, handles)
        xTaskCreatePinnedToCore(lambda _: vTaskDelay(portMAX_DELAY), "pinned", 2048, None, 1,
                                pinned, 1)
        handles.append(pinned[0])
        out.append(("count", uxTaskGetNumberOfTasks()))
        out.append(("core", xTaskGetCoreID(handles[0]), xTaskGetAffinity(handles[1]),
                    xTaskGetCoreID(None)))
        out.append(("state", xTaskGetSchedulerState()))
        vTaskSuspendAll()
        out.append(("state", xTaskGetSchedulerState()))
        xTaskResumeAll()
        vTaskDelete(handles[0])
        out.append(("count", uxTaskGetNumberOfTasks()))
        vTaskDelete(handles[1])
        vTaskDelete(None)

    run(app_main, until_ms=5)
    assert out == [("count", 4), ("count", 6), ("core", tskNO_AFFINITY, 1, 0),
                   ("state", taskSCHEDULER_RUNNING), ("state", taskSCHEDULER_SUSPENDED),
                   ("count", 5)]


def test_static_variants_create_working_objects_and_need_their_buffers() -> None:
    out: list = []

    def app_main() -> None:
        c = xSemaphoreCreateCountingStatic(3, 1, bytearray(80))
        r = xSemaphoreCreateRecursiveMutexStatic(bytearray(80))
        g = xEventGroupCreateStatic(bytearray(32))
        sb = xStreamBufferCreateStatic(8, 1, bytearray(9), bytearray(40))
        mb = xMessageBufferCreateStatic(16, bytearray(17), bytearray(40))
        t = xTaskCreateStatic(lambda _: vTaskDelete(None), "st", 2048, None, 1, bytearray(2048),
                              bytearray(400))
        out.append([o.static for o in (c, r, g, sb, mb)] + [t.caps, t.affinity])
        out.append((xSemaphoreTake(c, 0), xSemaphoreTake(c, 0)))
        vTaskDelete(None)

    run(app_main, until_ms=5)
    assert out == [[True] * 5 + ["static", None], (pdTRUE, pdFALSE)]

    def bad() -> None:
        xSemaphoreCreateBinaryStatic(None)
    k = run(bad, until_ms=5)
    assert "NULL static buffer" in k.findings[0].message


def test_notify_and_query_from_isr_returns_the_previous_value() -> None:
    out: list = []

    def app_main() -> None:
        me = current_kernel().current_task
        xTaskNotifyAndQuery(me, 0x5, eSetBits, None)

        def isr() -> None:
            prev, woken = [None], [pdFALSE]
            r = xTaskNotifyAndQueryFromISR(me, 0x2, eSetBits, prev, woken)
            out.append((r, prev[0], woken[0]))
            r2 = xTaskNotifyAndQueryFromISR(me, 9, eSetValueWithoutOverwrite, prev, None)
            out.append((r2, prev[0]))
        current_kernel().raise_interrupt(0, isr)
        vTaskDelay(1)
        out.append(ulTaskNotifyTake(pdTRUE, 0))
        vTaskDelete(None)

    run(app_main, until_ms=5)
    assert out == [(pdPASS, 0x5, pdFALSE), (pdFAIL, 0x7), 0x7]


def test_event_group_isr_calls_are_deferred_to_the_timer_service() -> None:
    """xEventGroupSetBitsFromISR / ClearBitsFromISR post a pended call to "Tmr Svc" (priority
    1): the bits change when it runs, after the busy priority-5 tasks on both cores let it;
    GetBitsFromISR reads at once."""
    log: list = []

    def app_main() -> None:
        g = xEventGroupCreateStatic(bytearray(32))
        k = current_kernel()

        def waiter(_: object) -> None:
            got = xEventGroupWaitBits(g, 0x4, pdFALSE, pdTRUE, portMAX_DELAY)
            log.append(("waiter", got, now()))
            vTaskDelete(None)

        def busy(_: object) -> None:
            from emu.freertos import cpu_us
            cpu_us(3000)
            vTaskDelete(None)

        def isr() -> None:
            log.append(("set", xEventGroupSetBitsFromISR(g, 0x6, None),
                        xEventGroupGetBitsFromISR(g)))
            log.append(("clear", xEventGroupClearBitsFromISR(g, 0x2)))

        xTaskCreatePinnedToCore(waiter, "waiter", 2048, None, 6, None, 0)
        xTaskCreatePinnedToCore(busy, "busy0", 2048, None, 5, None, 0)
        xTaskCreatePinnedToCore(busy, "busy1", 2048, None, 5, None, 1)
        k.raise_interrupt(0, isr, at_ns=1_000_000)
        vTaskDelay(5)
        log.append(("bits", xEventGroupGetBits(g)))
        vTaskDelete(None)

    k = run(app_main, until_ms=10)
    assert not k.findings
    assert log == [("set", pdPASS, 0), ("clear", pdPASS), ("waiter", 0x6, 3_000_000),
                   ("bits", 0x4)]


def test_indexed_notifications_are_independent() -> None:
    log: list = []

    def app_main() -> None:
        handles: list = [None]

        def worker(_: object) -> None:
            v = ulTaskNotifyTakeIndexed(2, pdTRUE, portMAX_DELAY)  # index 0 does not wake it
            log.append(("idx2", v, now()))
            value: list = [None]
            r = xTaskNotifyWaitIndexed(1, 0, 0xFF, value, 5)
            log.append(("idx1", r, value[0], now()))
            log.append(("idx0", ulTaskNotifyTake(pdTRUE, 0)))
            log.append(("cleared", xTaskNotifyStateClearIndexed(None, 3),
                        ulTaskNotifyValueClearIndexed(None, 1, 0)))
            vTaskDelete(None)

        xTaskCreatePinnedToCore(worker, "worker", 2048, None, 5, handles, 1)
        w = handles[0]
        vTaskDelay(1)
        xTaskNotifyGiveIndexed(w, 0)  # another index: the worker stays blocked
        xTaskNotifyIndexed(w, 1, 0x30, eSetBits)
        current_kernel().raise_interrupt(0, lambda: xTaskNotifyIndexedFromISR(w, 1, 0x1,
                                                                              eSetBits, None))
        vTaskDelay(1)
        xTaskNotifyIndexed(w, 2, 0, eIncrement)
        vTaskDelay(3)
        vTaskDelete(None)

    k = run(app_main, until_ms=10, freertos_config={"configTASK_NOTIFICATION_ARRAY_ENTRIES": 4})
    assert not k.findings
    assert log == [("idx2", 1, 2_000_000), ("idx1", pdTRUE, 0x31, 2_000_000), ("idx0", 1),
                   ("cleared", pdFALSE, 0)]


@pytest.mark.parametrize("entries,index", [(1, 1), (4, 4)])
def test_a_notification_index_too_high_asserts(entries: int, index: int) -> None:
    def app_main() -> None:
        xTaskNotifyGiveIndexed(current_kernel().current_task, index)

    k = Kernel(freertos_config={"configTASK_NOTIFICATION_ARRAY_ENTRIES": entries})
    k.run(app_main, until_ms=5)
    (f,) = k.findings
    assert f.kind == "misuse" and f"index {index} out of range" in f.message
    assert f"configTASK_NOTIFICATION_ARRAY_ENTRIES = {entries}" in f.message


def test_default_notification_array_has_one_entry() -> None:
    out: list = []

    def app_main() -> None:
        me = current_kernel().current_task
        out.append(xTaskNotifyGiveIndexed(me, 0))
        out.append(ulTaskNotifyTakeIndexed(0, pdTRUE, 0))
        out.append(current_kernel().config["configTASK_NOTIFICATION_ARRAY_ENTRIES"])
        q = xQueueCreateStatic(1, 0, None, bytearray(80))
        out.append(xQueueSend(q, 1, 0))
        vTaskDelete(None)

    run(app_main, until_ms=5)
    assert out == [pdPASS, 1, 1, pdTRUE]
