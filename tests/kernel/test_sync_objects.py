"""Semaphores, mutex priority inheritance, queues, notifications, event groups."""

from emu.freertos import (
    cpu_us,
    eIncrement,
    eNoAction,
    eSetBits,
    eSetValueWithoutOverwrite,
    eSetValueWithOverwrite,
    pdFAIL,
    pdFALSE,
    pdPASS,
    pdTRUE,
    portMAX_DELAY,
    ulTaskNotifyTake,
    uxQueueMessagesWaiting,
    uxSemaphoreGetCount,
    uxTaskPriorityGet,
    vTaskDelay,
    vTaskDelete,
    vTaskPrioritySet,
    xEventGroupCreate,
    xEventGroupGetBits,
    xEventGroupSetBits,
    xEventGroupSync,
    xEventGroupWaitBits,
    xQueueCreate,
    xQueueOverwrite,
    xQueuePeek,
    xQueueReceive,
    xQueueSend,
    xQueueSendToFront,
    xSemaphoreCreateBinary,
    xSemaphoreCreateCounting,
    xSemaphoreCreateMutex,
    xSemaphoreCreateRecursiveMutex,
    xSemaphoreGetMutexHolder,
    xSemaphoreGive,
    xSemaphoreGiveRecursive,
    xSemaphoreTake,
    xSemaphoreTakeRecursive,
    xTaskCreatePinnedToCore,
    xTaskNotify,
    xTaskNotifyGive,
    xTaskNotifyWait,
)
from emu.kernel import current_kernel

from .conftest import run


def now():
    return current_kernel().now_ns


def test_priority_inheritance_raises_holder_and_restores_it():
    seen = {}

    def app_main():
        m = xSemaphoreCreateMutex()

        def low(_):
            xSemaphoreTake(m, portMAX_DELAY)
            cpu_us(3000)  # high blocks on m at 1 ms: low now runs at high's priority
            seen["during"] = uxTaskPriorityGet(None)
            xSemaphoreGive(m)
            seen["after"] = uxTaskPriorityGet(None)
            vTaskDelete(None)

        def high(_):
            vTaskDelay(1)
            xSemaphoreTake(m, portMAX_DELAY)
            seen["high_got"] = now()
            seen["holder"] = xSemaphoreGetMutexHolder(m).name
            xSemaphoreGive(m)
            vTaskDelete(None)

        vTaskPrioritySet(None, 20)
        xTaskCreatePinnedToCore(low, "low", 2048, None, 2, None, 0)
        xTaskCreatePinnedToCore(high, "high", 2048, None, 8, None, 0)
        vTaskDelete(None)

    k = run(app_main, until_ms=20)
    assert seen == {"during": 8, "after": 2, "high_got": 3_000_000, "holder": "high"}
    assert not k.findings


def test_inheritance_kept_while_another_mutex_is_held():
    seen = {}

    def app_main():
        m1 = xSemaphoreCreateMutex()
        m2 = xSemaphoreCreateMutex()

        def low(_):
            xSemaphoreTake(m1, portMAX_DELAY)
            xSemaphoreTake(m2, portMAX_DELAY)
            cpu_us(2500)
            seen["raised"] = uxTaskPriorityGet(None)
            xSemaphoreGive(m2)  # still holds m1: FreeRTOS keeps the inherited priority
            seen["holding_m1"] = uxTaskPriorityGet(None)
            xSemaphoreGive(m1)
            seen["none_held"] = uxTaskPriorityGet(None)
            vTaskDelete(None)

        def high(_):
            vTaskDelay(1)
            xSemaphoreTake(m2, portMAX_DELAY)
            xSemaphoreGive(m2)
            vTaskDelete(None)

        vTaskPrioritySet(None, 20)
        xTaskCreatePinnedToCore(low, "low", 2048, None, 2, None, 0)
        xTaskCreatePinnedToCore(high, "high", 2048, None, 8, None, 0)
        vTaskDelete(None)

    run(app_main, until_ms=30)
    assert seen == {"raised": 8, "holding_m1": 8, "none_held": 2}


def test_inherited_priority_dropped_when_the_waiter_times_out():
    seen = {}

    def app_main():
        m = xSemaphoreCreateMutex()

        def low(_):
            xSemaphoreTake(m, portMAX_DELAY)
            cpu_us(2000)
            seen["raised"] = uxTaskPriorityGet(None)
            cpu_us(4000)  # high's take times out at 4 ms
            seen["after_timeout"] = uxTaskPriorityGet(None)
            xSemaphoreGive(m)
            vTaskDelete(None)

        def high(_):
            vTaskDelay(1)
            seen["take"] = (xSemaphoreTake(m, 3), now())
            vTaskDelete(None)

        vTaskPrioritySet(None, 20)
        xTaskCreatePinnedToCore(low, "low", 2048, None, 2, None, 0)
        xTaskCreatePinnedToCore(high, "high", 2048, None, 8, None, 0)
        vTaskDelete(None)

    run(app_main, until_ms=30)
    assert seen == {"raised": 8, "take": (pdFALSE, 4_000_000), "after_timeout": 2}


def test_waiters_wake_highest_priority_first_fifo_among_equals():
    order = []

    def app_main():
        s = xSemaphoreCreateBinary()

        def waiter(name):
            def body(_):
                xSemaphoreTake(s, portMAX_DELAY)
                order.append(name)
                vTaskDelete(None)
            return body
        vTaskPrioritySet(None, 20)
        for name, prio in (("p3a", 3), ("p5", 5), ("p3b", 3), ("p4", 4)):
            xTaskCreatePinnedToCore(waiter(name), name, 2048, None, prio, None, 1)
        vTaskDelay(1)
        for _ in range(4):
            xSemaphoreGive(s)
            vTaskDelay(1)
        vTaskDelete(None)

    run(app_main)
    assert order == ["p5", "p4", "p3a", "p3b"]


def test_counting_semaphore_and_binary_give_when_full():
    out = []

    def app_main():
        c = xSemaphoreCreateCounting(3, 1)
        out.append(uxSemaphoreGetCount(c))
        out.append(xSemaphoreGive(c))
        out.append(xSemaphoreGive(c))
        out.append(xSemaphoreGive(c))  # full: fails
        out.append(uxSemaphoreGetCount(c))
        b = xSemaphoreCreateBinary()
        out.append(xSemaphoreTake(b, 0))
        out.append(xSemaphoreGive(b))
        out.append(xSemaphoreGive(b))
        vTaskDelete(None)

    run(app_main)
    assert out == [1, pdTRUE, pdTRUE, pdFALSE, 3, pdFALSE, pdTRUE, pdFALSE]


def test_recursive_mutex():
    out = []

    def app_main():
        m = xSemaphoreCreateRecursiveMutex()
        out.append(xSemaphoreTakeRecursive(m, 0))
        out.append(xSemaphoreTakeRecursive(m, 0))
        xSemaphoreGiveRecursive(m)
        out.append(xSemaphoreGetMutexHolder(m) is not None)
        xSemaphoreGiveRecursive(m)
        out.append(xSemaphoreGetMutexHolder(m))
        vTaskDelete(None)

    run(app_main)
    assert out == [pdTRUE, pdTRUE, True, None]


def test_take_timeout_wakes_on_tick_boundary():
    t = {}

    def app_main():
        s = xSemaphoreCreateBinary()
        cpu_us(400)
        t["r"] = xSemaphoreTake(s, 5)
        t["at"] = now()
        vTaskDelete(None)

    run(app_main)
    assert t == {"r": pdFALSE, "at": 5_000_000}


def test_queue_fifo_front_peek_copy_and_depth():
    out = []

    def app_main():
        q = xQueueCreate(3, 0)
        item = [1, 2]
        xQueueSend(q, item, 0)
        item.append(3)  # the queue holds a copy, as C's memcpy
        xQueueSend(q, "b", 0)
        xQueueSendToFront(q, "front", 0)
        out.append(xQueueSend(q, "x", 0))  # full
        out.append(uxQueueMessagesWaiting(q))
        buf = [None]
        xQueuePeek(q, buf, 0)
        out.append(buf[0])
        for _ in range(3):
            xQueueReceive(q, buf, 0)
            out.append(buf[0])
        out.append(xQueueReceive(q, buf, 0))
        vTaskDelete(None)

    run(app_main)
    assert out == [pdFALSE, 3, "front", "front", [1, 2], "b", pdFALSE]


def test_queue_blocked_receiver_and_sender():
    out = []

    def app_main():
        q = xQueueCreate(1, 0)

        def consumer(_):
            buf = [None]
            for _ in range(3):
                xQueueReceive(q, buf, portMAX_DELAY)
                out.append((buf[0], now()))
                vTaskDelay(2)
            vTaskDelete(None)
        xTaskCreatePinnedToCore(consumer, "cons", 2048, None, 3, None, 1)
        for i in range(3):
            xQueueSend(q, i, portMAX_DELAY)
        vTaskDelete(None)

    run(app_main)
    assert out == [(0, 0), (1, 2_000_000), (2, 4_000_000)]


def test_queue_overwrite_replaces_item():
    out = []

    def app_main():
        q = xQueueCreate(1, 2)
        xQueueOverwrite(q, b"\x01\x00")
        xQueueOverwrite(q, b"\x02\x00")
        buf = [None]
        xQueueReceive(q, buf, 0)
        out.append(buf[0])
        out.append(uxQueueMessagesWaiting(q))
        vTaskDelete(None)

    run(app_main)
    assert out == [b"\x02\x00", 0]


def test_notification_counting_and_clear_vs_decrement():
    out = []

    def app_main():
        me = current_kernel().current_task
        for _ in range(3):
            xTaskNotifyGive(me)
        out.append(ulTaskNotifyTake(pdFALSE, 0))  # decrement: returns 3, leaves 2
        out.append(ulTaskNotifyTake(pdTRUE, 0))  # clear: returns 2, leaves 0
        out.append(ulTaskNotifyTake(pdTRUE, 0))
        vTaskDelete(None)

    run(app_main)
    assert out == [3, 2, 0]


def test_notify_actions_and_wait():
    out = []

    def app_main():
        me = current_kernel().current_task
        v = [0]
        xTaskNotify(me, 0b0101, eSetBits)
        xTaskNotify(me, 0b0010, eSetBits)
        out.append(xTaskNotifyWait(0, 0xFFFFFFFF, v, 0))
        out.append(v[0])
        out.append(xTaskNotify(me, 7, eSetValueWithoutOverwrite))
        out.append(xTaskNotify(me, 9, eSetValueWithoutOverwrite))  # pending: fails
        xTaskNotifyWait(0, 0, v, 0)
        out.append(v[0])
        xTaskNotify(me, 11, eSetValueWithOverwrite)
        xTaskNotify(me, 0, eIncrement)
        xTaskNotify(me, 0, eNoAction)
        xTaskNotifyWait(0, 0, v, 0)
        out.append(v[0])
        out.append(xTaskNotifyWait(0, 0, v, 2))  # nothing pending: times out
        vTaskDelete(None)

    run(app_main)
    assert out == [pdTRUE, 0b0111, pdPASS, pdFAIL, 7, 12, pdFALSE]


def test_notify_wakes_blocked_task_and_timeout():
    out = []

    def app_main():
        def waiter(_):
            out.append(ulTaskNotifyTake(pdTRUE, 10))
            out.append(now())
            out.append(ulTaskNotifyTake(pdTRUE, 3))
            out.append(now())
            vTaskDelete(None)
        h = [None]
        xTaskCreatePinnedToCore(waiter, "w", 2048, None, 3, h, 1)
        vTaskDelay(2)
        xTaskNotifyGive(h[0])
        vTaskDelete(None)

    run(app_main)
    assert out == [1, 2_000_000, 0, 5_000_000]


def test_event_group_any_all_clear_on_exit_and_sync():
    out = []

    def app_main():
        eg = xEventGroupCreate()

        def any_waiter(_):
            out.append(("any", xEventGroupWaitBits(eg, 0b011, pdFALSE, pdFALSE, portMAX_DELAY)))
            vTaskDelete(None)

        def all_waiter(_):
            out.append(("all", xEventGroupWaitBits(eg, 0b110, pdTRUE, pdTRUE, portMAX_DELAY),
                        now()))
            vTaskDelete(None)
        xTaskCreatePinnedToCore(any_waiter, "any", 2048, None, 3, None, 0)
        xTaskCreatePinnedToCore(all_waiter, "all", 2048, None, 3, None, 0)
        xEventGroupSetBits(eg, 0b010)
        vTaskDelay(1)
        xEventGroupSetBits(eg, 0b100)
        out.append(("bits", xEventGroupGetBits(eg)))
        vTaskDelete(None)

    run(app_main)
    assert out == [("any", 0b010), ("all", 0b110, 1_000_000), ("bits", 0)]


def test_event_group_sync_rendezvous():
    out = []

    def app_main():
        eg = xEventGroupCreate()

        def party(bit, delay):
            def body(_):
                vTaskDelay(delay)
                xEventGroupSync(eg, bit, 0b111, portMAX_DELAY)
                out.append((bit, now()))
                vTaskDelete(None)
            return body
        xTaskCreatePinnedToCore(party(1, 1), "p1", 2048, None, 3, None, 1)
        xTaskCreatePinnedToCore(party(2, 3), "p2", 2048, None, 3, None, 1)
        xTaskCreatePinnedToCore(party(4, 2), "p4", 2048, None, 3, None, 0)
        vTaskDelete(None)

    run(app_main)
    assert sorted(out) == [(1, 3_000_000), (2, 3_000_000), (4, 3_000_000)]
