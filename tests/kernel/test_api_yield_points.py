"""An API call finishes its own state changes before the yield it causes (FreeRTOS runs each
call as one critical section, or with the scheduler suspended, and yields at its end)."""

from __future__ import annotations

from emu.explore import explore
from emu.freertos import (
    cpu_us,
    portMAX_DELAY,
    uxTaskPriorityGet,
    vEventGroupDelete,
    vTaskDelay,
    vTaskDelete,
    vTaskPrioritySet,
    xEventGroupCreate,
    xEventGroupSync,
    xEventGroupWaitBits,
    xQueueCreate,
    xQueuePeek,
    xQueueReceive,
    xQueueSend,
    xSemaphoreCreateMutex,
    xSemaphoreGive,
    xSemaphoreTake,
    xTaskCreatePinnedToCore,
)
from emu.kernel import current_kernel
from emu.shared import Shared
from emu.testing import Schedule, choice_points, fails

from .conftest import run


def now() -> int:
    return current_kernel().now_ns


def test_mutex_give_wakes_the_inheriting_taker_before_a_middle_task_runs() -> None:
    """L (2) holds, H (6) blocks on the mutex so L inherits 6, M (4) is ready: when L gives,
    H takes at 3 ms and runs, then M, then L (no inversion invented by the give)."""
    log: list[tuple] = []

    def app_main() -> None:
        vTaskPrioritySet(None, 10)
        m = xSemaphoreCreateMutex()

        def low(_: object) -> None:
            xSemaphoreTake(m, portMAX_DELAY)
            cpu_us(3000)
            log.append(("L prio before give", now(), uxTaskPriorityGet(None)))
            xSemaphoreGive(m)
            log.append(("L after give", now(), uxTaskPriorityGet(None)))
            vTaskDelete(None)

        def high(_: object) -> None:
            vTaskDelay(1)
            xSemaphoreTake(m, portMAX_DELAY)
            log.append(("H took", now()))
            cpu_us(100)
            xSemaphoreGive(m)
            vTaskDelete(None)

        def mid(_: object) -> None:
            vTaskDelay(1)
            log.append(("M runs", now()))
            cpu_us(2000)
            vTaskDelete(None)

        xTaskCreatePinnedToCore(low, "L", 2048, None, 2, None, 0)
        xTaskCreatePinnedToCore(high, "H", 2048, None, 6, None, 0)
        xTaskCreatePinnedToCore(mid, "M", 2048, None, 4, None, 0)
        vTaskDelete(None)

    k = run(app_main, until_ms=20)
    assert not k.findings
    assert log == [("L prio before give", 3_000_000, 6), ("H took", 3_000_000),
                   ("M runs", 3_100_000), ("L after give", 5_100_000, 2)]


def _barrier(log: list[tuple], data: Shared | None = None) -> None:
    vTaskPrioritySet(None, 10)  # create both parties before either runs
    g = xEventGroupCreate()

    def party(arg: object) -> None:
        bit, other = arg  # type: ignore[misc]
        if data is not None and bit == 1:
            data.set(42)
        cpu_us(10)
        got = xEventGroupSync(g, bit, 0x3, portMAX_DELAY)
        seen = data.get() if data is not None else None
        log.append((bit, got & 0x3, seen))
        vTaskDelete(None)

    xTaskCreatePinnedToCore(party, "a", 2048, (1, 2), 5, None, 0)
    xTaskCreatePinnedToCore(party, "b", 2048, (2, 1), 5, None, 1)


def test_event_group_sync_is_a_barrier_under_every_hold() -> None:
    """A task held at xEventGroupSync's scheduling point while the other arrives still meets
    it: the bits are read after the point, so no schedule deadlocks a correct barrier."""
    def app_main() -> None:
        log: list[tuple] = []
        current_kernel().hw["log"] = log
        _barrier(log)
        vTaskDelete(None)

    def both_passed(k: object) -> bool:
        return sorted(k.hw["log"]) == [(1, 3, None), (2, 3, None)]  # type: ignore[attr-defined]

    n = choice_points(app_main, until_ms=5)
    for i in range(n):
        for hold_us in (1, 5, 10, 20, 50, 200):
            s = Schedule(plan=((i, hold_us),))
            assert not fails(app_main, s, until_ms=5, check=both_passed, detectors=None), str(s)
    res = explore(app_main, runs=300, until_ms=5, check=both_passed, fail_on="warning")
    assert not res.failed, str(res.finding)


def test_event_group_sync_orders_data_for_the_last_to_arrive() -> None:
    """Data written before the barrier by one party and read after it by the other is
    ordered by the barrier (happens-before for the last arriver too): no race reported."""
    def app_main() -> None:
        _barrier([], Shared("published", 0))
        vTaskDelete(None)

    res = explore(app_main, runs=300, until_ms=5, fail_on="warning")
    assert not res.failed, str(res.finding)


def test_event_group_sync_last_arrival_yields_to_a_woken_higher_task_at_the_end() -> None:
    log: list[str] = []

    def app_main() -> None:
        vTaskPrioritySet(None, 10)
        g = xEventGroupCreate()

        def high(_: object) -> None:
            xEventGroupSync(g, 0x1, 0x3, portMAX_DELAY)
            log.append("high passed")
            vTaskDelete(None)

        def low(_: object) -> None:
            vTaskDelay(1)
            got = xEventGroupSync(g, 0x2, 0x3, portMAX_DELAY)
            log.append(f"low passed {got & 3}")
            vTaskDelete(None)

        xTaskCreatePinnedToCore(high, "high", 2048, None, 6, None, 0)
        xTaskCreatePinnedToCore(low, "low", 2048, None, 3, None, 0)
        vTaskDelete(None)

    run(app_main, until_ms=10)
    assert log == ["high passed", "low passed 3"]


def test_event_group_delete_yields_to_a_woken_higher_task_before_returning() -> None:
    log: list[tuple] = []

    def app_main() -> None:
        vTaskPrioritySet(None, 10)
        g = xEventGroupCreate()

        def waiter(_: object) -> None:
            got = xEventGroupWaitBits(g, 0x1, True, True, portMAX_DELAY)
            log.append(("waiter woke", got))
            vTaskDelete(None)

        def deleter(_: object) -> None:
            vTaskDelay(1)
            vEventGroupDelete(g)
            log.append(("delete returned",))
            vTaskDelete(None)

        xTaskCreatePinnedToCore(waiter, "waiter", 2048, None, 6, None, 0)
        xTaskCreatePinnedToCore(deleter, "deleter", 2048, None, 3, None, 0)
        vTaskDelete(None)

    run(app_main, until_ms=10)
    assert log == [("waiter woke", 0), ("delete returned",)]


def test_queue_peek_that_wakes_a_higher_receiver_yields_at_its_end() -> None:
    """A peek leaves the item and lets the next receiver try: if that receiver outranks the
    peeking task on its core, it runs as the peek returns, not at a later scheduling point."""
    log: list[tuple] = []

    def app_main() -> None:
        vTaskPrioritySet(None, 10)
        q = xQueueCreate(2, 0)

        def first(_: object) -> None:  # highest waiter; core 1 is busy when it is woken
            buf = [None]
            xQueueReceive(q, buf, 10)
            log.append(("first got", buf[0], now()))
            vTaskDelete(None)

        def hog(_: object) -> None:
            vTaskDelay(1)
            cpu_us(5000)
            vTaskDelete(None)

        def second(_: object) -> None:
            buf = [None]
            xQueueReceive(q, buf, portMAX_DELAY)
            log.append(("second got", buf[0], now()))
            vTaskDelete(None)

        def peeker(_: object) -> None:
            vTaskDelay(2)
            xQueueSend(q, "x", 0)  # wakes first (core 1 is hogged: it cannot run yet)
            buf = [None]
            xQueuePeek(q, buf, 0)  # wakes second, which outranks the peeker on core 0
            log.append(("peeked", buf[0], now()))
            vTaskDelete(None)

        xTaskCreatePinnedToCore(first, "first", 2048, None, 7, None, 1)
        xTaskCreatePinnedToCore(hog, "hog", 2048, None, 9, None, 1)
        xTaskCreatePinnedToCore(second, "second", 2048, None, 5, None, 0)
        xTaskCreatePinnedToCore(peeker, "peeker", 2048, None, 3, None, 0)
        vTaskDelete(None)

    k = run(app_main, until_ms=20)
    assert not k.findings
    assert log[:2] == [("second got", "x", 2_000_000), ("peeked", "x", 2_000_000)]
    # first was woken by the send but ran only at 6 ms: the item was gone, it waited on
    assert log[2] == ("first got", None, 10_000_000)
