"""Queues, semaphores and event groups as FreeRTOS defines them: deletion (what the chip
defines, and findings naming the hazard where it does not), semaphore handles as queue
handles, queue sets, stream and message buffers."""

from __future__ import annotations

from emu.freertos import (
    cpu_us,
    pdFAIL,
    pdFALSE,
    pdPASS,
    pdTRUE,
    portMAX_DELAY,
    uxQueueMessagesWaiting,
    uxQueueSpacesAvailable,
    uxSemaphoreGetCount,
    vEventGroupDelete,
    vMessageBufferDelete,
    vQueueDelete,
    vSemaphoreDelete,
    vStreamBufferDelete,
    vTaskDelay,
    vTaskDelete,
    vTaskPrioritySet,
    vTaskSuspendAll,
    xEventGroupCreate,
    xEventGroupWaitBits,
    xMessageBufferCreate,
    xMessageBufferIsEmpty,
    xMessageBufferNextLengthBytes,
    xMessageBufferReceive,
    xMessageBufferSend,
    xMessageBufferSendFromISR,
    xMessageBufferSpacesAvailable,
    xPortGetCoreID,
    xQueueAddToSet,
    xQueueCreate,
    xQueueCreateSet,
    xQueueOverwrite,
    xQueuePeekFromISR,
    xQueueReceive,
    xQueueRemoveFromSet,
    xQueueReset,
    xQueueSelectFromSet,
    xQueueSelectFromSetFromISR,
    xQueueSend,
    xSemaphoreCreateBinary,
    xSemaphoreCreateCounting,
    xSemaphoreCreateMutex,
    xSemaphoreCreateRecursiveMutex,
    xSemaphoreGetMutexHolder,
    xSemaphoreGive,
    xSemaphoreGiveFromISR,
    xSemaphoreTake,
    xSemaphoreTakeRecursive,
    xStreamBufferBytesAvailable,
    xStreamBufferCreate,
    xStreamBufferIsFull,
    xStreamBufferReceive,
    xStreamBufferReset,
    xStreamBufferSend,
    xStreamBufferSetTriggerLevel,
    xStreamBufferSpacesAvailable,
    xTaskCreatePinnedToCore,
    xTaskNotifyGive,
    xTaskResumeAll,
)
from emu.kernel import current_kernel

from .conftest import run


def now() -> int:
    return current_kernel().now_ns


# ---------------------------------------------------------------------- deletion

def test_event_group_delete_wakes_waiters_in_wait_order_and_resume_switches_first() -> None:
    """Waiters A (prio 4) then B (prio 6), both pinned to the deleting task's core 0, and C
    (prio 5) pinned to core 1: C starts on core 1 at once (its core's scheduler runs); A and B
    are pending-ready until xTaskResumeAll, which switches to B, then A (both above the
    deleter's 3), before vEventGroupDelete returns; all get 0."""
    log: list[tuple] = []

    def app_main() -> None:
        g = xEventGroupCreate()

        def waiter(name: str):
            def body(_: object) -> None:
                got = xEventGroupWaitBits(g, 0x1, pdTRUE, pdTRUE, portMAX_DELAY)
                log.append((name, got, now(), xPortGetCoreID()))
                vTaskDelete(None)
            return body

        def deleter(_: object) -> None:
            vTaskDelay(1)  # every waiter is waiting
            vEventGroupDelete(g)
            log.append(("delete returned", now()))
            cpu_us(100)
            vTaskDelete(None)

        xTaskCreatePinnedToCore(waiter("A"), "A", 2048, None, 4, None, 0)
        xTaskCreatePinnedToCore(waiter("B"), "B", 2048, None, 6, None, 0)
        xTaskCreatePinnedToCore(waiter("C"), "C", 2048, None, 5, None, 1)
        xTaskCreatePinnedToCore(deleter, "deleter", 2048, None, 3, None, 0)
        vTaskDelete(None)

    k = run(app_main, until_ms=10)
    assert not k.findings
    assert [e for e in log if e[0] != "C"] == [("B", 0, 1_000_000, 0), ("A", 0, 1_000_000, 0),
                                               ("delete returned", 1_000_000)]
    assert ("C", 0, 1_000_000, 1) in log


def test_deleting_a_mutex_whose_holder_was_deleted_runs_on() -> None:
    """vQueueDelete has no holder check: delete the blocked tasks, then their mutex."""
    out: list = []

    def app_main() -> None:
        m = xSemaphoreCreateMutex()
        handles: list = [None]

        def holder(_: object) -> None:
            xSemaphoreTake(m, portMAX_DELAY)
            vTaskDelay(portMAX_DELAY)

        xTaskCreatePinnedToCore(holder, "holder", 2048, None, 5, handles, 0)
        vTaskDelete(handles[0])
        vSemaphoreDelete(m)
        out.append("ran on")
        vTaskDelete(None)

    k = run(app_main, until_ms=5)
    assert out == ["ran on"] and not k.findings


def test_deleting_a_mutex_a_live_task_holds_is_a_finding_and_its_give_panics() -> None:
    def app_main() -> None:
        m = xSemaphoreCreateMutex()

        def holder(_: object) -> None:
            xSemaphoreTake(m, portMAX_DELAY)
            vTaskDelay(2)
            xSemaphoreGive(m)  # a use of freed memory
            vTaskDelete(None)

        xTaskCreatePinnedToCore(holder, "holder", 2048, None, 5, None, 0)
        vSemaphoreDelete(m)
        vTaskDelete(None)

    k = run(app_main, until_ms=5)
    first, second = k.findings
    assert first.kind == "misuse" and first.severity == "error" and first.time_ns == 0
    assert first.data["hazard"] == "delete_held_mutex" and "held by live task 'holder'" in \
        first.message
    assert second.severity == "failure" and second.task == "holder" and \
        "use of deleted mutex" in second.message and second.time_ns == 2_000_000


def test_deleting_a_queue_tasks_wait_on_is_a_finding_and_they_time_out() -> None:
    log: list = []

    def app_main() -> None:
        q = xQueueCreate(1, 4)
        s = xSemaphoreCreateBinary()

        def rx(_: object) -> None:
            log.append(("rx", xQueueReceive(q, [None], 3), now()))
            vTaskDelete(None)

        def taker(_: object) -> None:
            log.append(("take", xSemaphoreTake(s, 2), now()))
            vTaskDelete(None)

        xTaskCreatePinnedToCore(rx, "rx", 2048, None, 5, None, 0)
        xTaskCreatePinnedToCore(taker, "taker", 2048, None, 5, None, 0)
        vQueueDelete(q)
        vSemaphoreDelete(s)
        vTaskDelay(5)
        vTaskDelete(None)

    k = run(app_main, until_ms=10)
    assert [f.data["hazard"] for f in k.findings] == ["delete_with_waiters"] * 2
    assert [f.severity for f in k.findings] == ["error", "error"]
    assert "(rx)" in k.findings[0].message and "(taker)" in k.findings[1].message
    assert sorted(log) == [("rx", pdFALSE, 3_000_000), ("take", pdFALSE, 2_000_000)]


# ---------------------------------------------------------------------- semaphore = queue

def test_semaphore_handles_work_as_queue_handles() -> None:
    out: list = []

    def app_main() -> None:
        c = xSemaphoreCreateCounting(5, 2)
        b = xSemaphoreCreateBinary()
        m = xSemaphoreCreateMutex()
        out.append([(uxQueueMessagesWaiting(x), uxQueueSpacesAvailable(x)) for x in (c, b, m)])
        xSemaphoreGive(c)
        xSemaphoreTake(m, 0)
        out.append([(uxQueueMessagesWaiting(x), uxQueueSpacesAvailable(x)) for x in (c, b, m)])
        out.append(xQueueReset(c))
        out.append((uxSemaphoreGetCount(c), xSemaphoreTake(c, 0)))
        vTaskDelete(None)

    k = run(app_main, until_ms=5)
    assert not k.findings
    assert out == [[(2, 3), (0, 1), (1, 0)], [(3, 2), (0, 1), (0, 1)], pdPASS, (0, pdFALSE)]


def test_reset_of_a_held_mutex_clears_the_holder_as_freertos_shared_fields_do() -> None:
    """xQueueReset writes the mutex's holder and recursion fields (they share the queue
    pointers' union) to NULL: nobody holds it, the count is 0, a take now waits; a give by
    anyone then succeeds and a take after it works."""
    out: list = []

    def app_main() -> None:
        m = xSemaphoreCreateRecursiveMutex()
        xSemaphoreTakeRecursive(m, 0)
        xSemaphoreTakeRecursive(m, 0)
        out.append(xQueueReset(m))
        out.append((xSemaphoreGetMutexHolder(m), uxQueueMessagesWaiting(m),
                    xSemaphoreTakeRecursive(m, 1)))
        bm = xSemaphoreCreateMutex()
        xQueueReset(bm)
        out.append((xSemaphoreGive(bm), xSemaphoreTake(bm, 0)))
        vTaskDelete(None)

    k = run(app_main, until_ms=5)
    assert out == [pdPASS, (None, 0, pdFALSE), (pdTRUE, pdTRUE)]
    (f,) = k.findings
    assert f.severity == "warning" and f.data["hazard"] == "reset_held_mutex"


def test_queue_reset_wakes_one_waiting_sender_and_yields_to_it() -> None:
    log: list = []

    def app_main() -> None:
        q = xQueueCreate(1, 0)
        xQueueSend(q, 1, 0)

        def sender(name: str):
            def body(_: object) -> None:
                log.append((name, xQueueSend(q, name, portMAX_DELAY), now()))
                vTaskDelete(None)
            return body

        xTaskCreatePinnedToCore(sender("s1"), "s1", 2048, None, 5, None, 0)
        xTaskCreatePinnedToCore(sender("s2"), "s2", 2048, None, 4, None, 0)
        vTaskDelay(1)
        log.append(("reset", xQueueReset(q)))
        log.append(("after reset", uxQueueMessagesWaiting(q)))
        vTaskDelete(None)

    run(app_main, until_ms=5)
    assert log == [("s1", pdTRUE, 1_000_000), ("reset", pdPASS), ("after reset", 1)]


def test_queue_peek_from_isr_leaves_the_item() -> None:
    out: list = []

    def app_main() -> None:
        q = xQueueCreate(2, 0)

        def isr() -> None:
            buf: list = [None]
            out.append((xQueuePeekFromISR(q, buf), buf[0]))
        k = current_kernel()
        k.raise_interrupt(0, isr)
        vTaskDelay(1)
        xQueueSend(q, "x", 0)
        k.raise_interrupt(0, isr)
        vTaskDelay(1)
        out.append(uxQueueMessagesWaiting(q))
        vTaskDelete(None)

    k = run(app_main, until_ms=5)
    assert not k.findings and out == [(pdFALSE, None), (pdTRUE, "x"), 1]


def test_mutex_given_from_isr_wakes_a_taker_that_then_holds_it() -> None:
    log: list = []

    def app_main() -> None:
        m = xSemaphoreCreateMutex()
        k = current_kernel()
        k.raise_interrupt(0, lambda: log.append(("isr take", xSemaphoreGiveFromISR(m))))

        def taker(_: object) -> None:
            log.append(("took", xSemaphoreTake(m, portMAX_DELAY), now(),
                        xSemaphoreGetMutexHolder(m).name))
            vTaskDelete(None)

        from emu.freertos import xSemaphoreTakeFromISR
        k.raise_interrupt(0, lambda: log.append(("isr take", xSemaphoreTakeFromISR(m))),
                          at_ns=500_000)
        vTaskDelay(1)
        xTaskCreatePinnedToCore(taker, "taker", 2048, None, 5, None, 1)
        k.raise_interrupt(0, lambda: log.append(("isr give", xSemaphoreGiveFromISR(m))),
                          at_ns=1_500_000)
        vTaskDelay(2)
        vTaskDelete(None)

    k = run(app_main, until_ms=5)
    assert not k.findings
    assert log == [("isr take", pdFALSE), ("isr take", pdTRUE), ("isr give", pdTRUE),
                   ("took", pdTRUE, 1_500_000, "taker")]


# ---------------------------------------------------------------------- queue sets

def test_queue_set_selects_members_in_event_order() -> None:
    """A set over a queue and a binary semaphore: the reader blocks on the set and wakes
    for each event in order; member receivers are not woken (the set's reader is)."""
    log: list = []

    def app_main() -> None:
        q = xQueueCreate(2, 0)
        s = xSemaphoreCreateBinary()
        qs = xQueueCreateSet(3)
        log.append(("add", xQueueAddToSet(q, qs), xQueueAddToSet(s, qs),
                    xQueueAddToSet(q, qs)))

        def reader(_: object) -> None:
            for _ in range(3):
                h = xQueueSelectFromSet(qs, portMAX_DELAY)
                if h is q:
                    buf: list = [None]
                    xQueueReceive(q, buf, 0)
                    log.append(("queue", buf[0], now()))
                else:
                    log.append(("sem", xSemaphoreTake(h, 0), now()))
            log.append(("timeout", xQueueSelectFromSet(qs, 2), now()))
            vTaskDelete(None)

        xTaskCreatePinnedToCore(reader, "reader", 2048, None, 5, None, 1)
        vTaskDelay(1)
        xQueueSend(q, "a", 0)
        vTaskDelay(1)
        xSemaphoreGive(s)
        xQueueSend(q, "b", 0)
        vTaskDelay(10)
        vTaskDelete(None)

    k = run(app_main, until_ms=20)
    assert not k.findings
    assert log == [("add", pdPASS, pdPASS, pdFAIL), ("queue", "a", 1_000_000),
                   ("sem", pdTRUE, 2_000_000), ("queue", "b", 2_000_000),
                   ("timeout", None, 4_000_000)]


def test_queue_set_membership_rules() -> None:
    """A member must be empty to join or leave; a mutex starts full so cannot join; an
    overwrite that replaces an item does not post a second event; select from an ISR."""
    out: list = []

    def app_main() -> None:
        qs = xQueueCreateSet(2)
        other = xQueueCreateSet(2)
        q = xQueueCreate(1, 0)
        out.append(xQueueAddToSet(xSemaphoreCreateMutex(), qs))
        out.append(xQueueAddToSet(q, qs))
        xQueueOverwrite(q, 1)
        xQueueOverwrite(q, 2)
        out.append(uxQueueMessagesWaiting(qs))
        out.append(xQueueRemoveFromSet(q, qs))  # not empty
        out.append(xQueueRemoveFromSet(q, other))  # not its set
        box: list = []
        current_kernel().raise_interrupt(0, lambda: box.append(xQueueSelectFromSetFromISR(qs)))
        vTaskDelay(1)
        out.append(box[0] is q)
        xQueueReceive(q, [None], 0)
        out.append(xQueueRemoveFromSet(q, qs))
        vTaskDelete(None)

    k = run(app_main, until_ms=5)
    assert not k.findings and out == [pdFAIL, pdPASS, 1, pdFAIL, pdFAIL, True, pdPASS]


def test_a_queue_set_too_short_for_its_members_asserts() -> None:
    def app_main() -> None:
        qs = xQueueCreateSet(1)
        q = xQueueCreate(2, 0)
        xQueueAddToSet(q, qs)
        xQueueSend(q, 1, 0)
        xQueueSend(q, 2, 0)
        vTaskDelete(None)

    k = run(app_main, until_ms=5)
    (f,) = k.findings
    assert f.kind == "misuse" and "overflows" in f.message


# ---------------------------------------------------------------------- stream buffers

def test_stream_buffer_trigger_level_wakes_the_reader() -> None:
    """The reader waits for any data; the writer's sends wake it only once the buffer holds
    the trigger level (4 bytes): 2 bytes at 1 ms, 3 more at 2 ms."""
    log: list = []

    def app_main() -> None:
        sb = xStreamBufferCreate(8, 4)

        def reader(_: object) -> None:
            buf = bytearray(8)
            n = xStreamBufferReceive(sb, buf, 8, portMAX_DELAY)
            log.append(("read", bytes(buf[:n]), now()))
            vTaskDelete(None)

        xTaskCreatePinnedToCore(reader, "reader", 2048, None, 5, None, 1)
        vTaskDelay(1)
        log.append(("sent", xStreamBufferSend(sb, b"ab", 2, 0)))
        vTaskDelay(1)
        log.append(("sent", xStreamBufferSend(sb, b"cde", 3, 0)))
        vTaskDelay(1)
        log.append(("left", xStreamBufferBytesAvailable(sb)))
        vTaskDelete(None)

    k = run(app_main, until_ms=5)
    assert not k.findings
    assert log == [("sent", 2), ("sent", 3), ("read", b"abcde", 2_000_000), ("left", 0)]


def test_stream_buffer_send_writes_what_fits_and_blocks_for_the_whole() -> None:
    """Without a block time a send writes what fits; with one it waits until all of it fits,
    and a timeout writes what fits then."""
    log: list = []

    def app_main() -> None:
        sb = xStreamBufferCreate(4, 1)
        log.append(("no wait", xStreamBufferSend(sb, b"abcdef", 6, 0),
                    xStreamBufferIsFull(sb), xStreamBufferSpacesAvailable(sb)))
        buf = bytearray(2)
        xStreamBufferReceive(sb, buf, 2, 0)
        log.append(("read", bytes(buf)))

        def drain(_: object) -> None:
            vTaskDelay(2)
            b2 = bytearray(4)
            log.append(("drained", xStreamBufferReceive(sb, b2, 4, 0), now()))
            vTaskDelete(None)

        xTaskCreatePinnedToCore(drain, "drain", 2048, None, 5, None, 1)
        log.append(("wait", xStreamBufferSend(sb, b"xyz", 3, 5), now()))
        log.append(("timeout", xStreamBufferSend(sb, b"1234", 4, 2), now()))
        log.append(("reset", xStreamBufferReset(sb), xStreamBufferBytesAvailable(sb)))
        log.append(("trigger", xStreamBufferSetTriggerLevel(sb, 5),
                    xStreamBufferSetTriggerLevel(sb, 0)))
        vTaskDelete(None)

    k = run(app_main, until_ms=10)
    assert not k.findings
    assert log == [("no wait", 4, pdTRUE, 0), ("read", b"ab"), ("drained", 2, 2_000_000),
                   ("wait", 3, 2_000_000), ("timeout", 1, 4_000_000), ("reset", pdPASS, 0),
                   ("trigger", pdFALSE, pdTRUE)]


def test_message_buffer_keeps_messages_whole() -> None:
    """Each message takes its length plus 4 bytes; a message that does not fit is not
    written; a reader buffer too small gets 0 and the message stays."""
    log: list = []

    def app_main() -> None:
        mb = xMessageBufferCreate(20)
        log.append(xMessageBufferSend(mb, b"hello", 5, 0))
        log.append(xMessageBufferSpacesAvailable(mb))
        log.append(xMessageBufferSend(mb, b"0123456789", 10, 0))  # 14 > 11 free
        log.append(xMessageBufferNextLengthBytes(mb))
        small = bytearray(3)
        log.append(xMessageBufferReceive(mb, small, 3, 0))
        big = bytearray(10)
        n = xMessageBufferReceive(mb, big, 10, 0)
        log.append((n, bytes(big[:n]), xMessageBufferIsEmpty(mb)))

        def reader(_: object) -> None:
            b2 = bytearray(16)
            n2 = xMessageBufferReceive(mb, b2, 16, portMAX_DELAY)
            log.append(("isr msg", bytes(b2[:n2]), now()))
            vTaskDelete(None)

        xTaskCreatePinnedToCore(reader, "reader", 2048, None, 5, None, 1)
        current_kernel().raise_interrupt(
            0, lambda: log.append(("isr sent", xMessageBufferSendFromISR(mb, b"irq", 3, None))),
            at_ns=1_500_000)
        vTaskDelay(3)
        vMessageBufferDelete(mb)
        vTaskDelete(None)

    k = run(app_main, until_ms=5)
    assert not k.findings
    assert log == [5, 11, 0, 5, 0, (5, b"hello", pdTRUE), ("isr sent", 3),
                   ("isr msg", b"irq", 1_500_000)]


def test_stream_buffer_has_one_reader_and_its_wait_uses_the_task_notification() -> None:
    """A receive that waits first clears the task's notification state (it waits on index 0):
    a notification given to r1 before it ran is lost and r1 times out at 3 ms; a second
    waiting reader asserts."""
    log: list = []

    def app_main() -> None:
        sb = xStreamBufferCreate(8, 1)

        def reader(name: str):
            def body(_: object) -> None:
                log.append((name, xStreamBufferReceive(sb, bytearray(4), 4, 3), now()))
                vTaskDelete(None)
            return body

        handles: list = [None]
        xTaskCreatePinnedToCore(reader("r1"), "r1", 2048, None, 5, handles, 1)
        xTaskNotifyGive(handles[0])  # r1 is ready on core 1 but has not run yet
        vTaskDelay(4)
        xTaskCreatePinnedToCore(reader("r2"), "r2", 2048, None, 5, None, 1)
        xTaskCreatePinnedToCore(reader("r3"), "r3", 2048, None, 5, None, 1)
        vTaskDelay(5)
        vStreamBufferDelete(sb)
        vTaskDelete(None)

    k = run(app_main, until_ms=10)
    assert log[0] == ("r1", 0, 3_000_000)
    fails = [f for f in k.findings if f.severity == "failure"]
    assert len(fails) == 1 and "a second task waits to receive" in fails[0].message


def test_suspended_scheduler_blocks_are_still_misuse() -> None:
    def app_main() -> None:
        vTaskPrioritySet(None, 3)
        vTaskSuspendAll()
        xStreamBufferReceive(xStreamBufferCreate(4, 1), bytearray(1), 1, 5)
        xTaskResumeAll()
        vTaskDelete(None)

    k = run(app_main, until_ms=5)
    (f,) = k.findings
    assert f.kind == "misuse" and "scheduler suspended" in f.message
