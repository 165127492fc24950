"""ESP-IDF SMP conformance of scheduling and task state: an idle core's tick picks up a ready
task the other core's suspended scheduler holds off, idle cores select by priority and
ready-list order, and a task woken under a suspended scheduler stays eBlocked until
xTaskResumeAll."""

from __future__ import annotations

from emu.choice import Strategy
from emu.freertos import (
    cpu_us,
    eBlocked,
    eDeleted,
    eReady,
    eRunning,
    eTaskGetState,
    portMAX_DELAY,
    ulTaskNotifyTake,
    vTaskDelay,
    vTaskDelete,
    vTaskNotifyGiveFromISR,
    vTaskPrioritySet,
    vTaskSuspend,
    vTaskSuspendAll,
    xPortGetCoreID,
    xTaskCreate,
    xTaskCreatePinnedToCore,
    xTaskResumeAll,
    xTaskResumeFromISR,
)
from emu.kernel import current_kernel

from .conftest import run


def now() -> int:
    return current_kernel().now_ns


def test_idle_core_tick_picks_up_a_task_held_off_by_a_suspended_scheduler() -> None:
    """Priority 5 on core 0 suspends the scheduler at 1 ms, creates an unpinned priority-6
    task and busy-waits 5 ms: core 1's tick at 2 ms starts the new task there (ESP-IDF's
    xTaskIncrementTickOtherCores), long before xTaskResumeAll at 6 ms."""
    log: list[tuple] = []

    def app_main() -> None:
        def new(_: object) -> None:
            log.append(("new runs", now(), xPortGetCoreID()))
            cpu_us(100)
            vTaskDelete(None)

        def holder(_: object) -> None:
            vTaskDelay(1)  # from an instant when core 1 idles ("Tmr Svc" waits on TmrQ)
            vTaskSuspendAll()
            xTaskCreate(new, "new", 2048, None, 6)
            cpu_us(5000)
            log.append(("resume", now(), xPortGetCoreID()))
            xTaskResumeAll()
            log.append(("holder after resume", now(), xPortGetCoreID()))
            vTaskDelete(None)

        xTaskCreatePinnedToCore(holder, "holder", 2048, None, 5, None, 0)
        vTaskDelete(None)

    k = run(app_main, until_ms=20)
    assert not k.findings
    assert log == [("new runs", 2_000_000, 1), ("resume", 6_000_000, 0),
                   ("holder after resume", 6_000_000, 0)]


class _Phase(Strategy):
    def choose(self, kind: str, n: int, task: object, index: int) -> int:
        return 300 if kind == "tick_phase" else 0


def test_core1_tick_phase_sets_when_the_idle_core_picks_it_up() -> None:
    """The pick-up happens at core 1's own tick: with a 300 µs tick phase, at 1.3 ms."""
    log: list[tuple] = []

    def app_main() -> None:
        def new(_: object) -> None:
            log.append((now(), xPortGetCoreID()))
            vTaskDelete(None)

        def holder(_: object) -> None:
            vTaskDelay(1)  # from an instant when core 1 idles ("Tmr Svc" waits on TmrQ)
            vTaskSuspendAll()
            xTaskCreate(new, "new", 2048, None, 6)
            cpu_us(5000)
            xTaskResumeAll()
            vTaskDelete(None)

        xTaskCreatePinnedToCore(holder, "holder", 2048, None, 5, None, 0)
        vTaskDelete(None)

    k = run(app_main, until_ms=20, strategy=_Phase())
    assert k.tick_phase_ns == 300_000
    assert log == [(1_300_000, 1)]


def test_idle_core_takes_an_earlier_ready_unpinned_task_before_a_new_pinned_one() -> None:
    """Core 0 (priority 2) suspends, creates unpinned U (3), then P (3) pinned to idle core 1:
    core 1 selects from the priority-3 ready list in order, so U runs on core 1 at once and P
    waits; resuming leaves core 0 with its own task (U is taken, P cannot run there)."""
    log: list[tuple] = []

    def app_main() -> None:
        def body(name: str):
            def f(_: object) -> None:
                log.append((name, now(), xPortGetCoreID()))
                cpu_us(500)
                log.append((name + " done", now()))
                vTaskDelete(None)
            return f

        def creator(_: object) -> None:
            vTaskSuspendAll()
            xTaskCreate(body("U"), "U", 2048, None, 3)
            xTaskCreatePinnedToCore(body("P"), "P", 2048, None, 3, None, 1)
            cpu_us(300)
            xTaskResumeAll()
            log.append(("creator after resume", now(), xPortGetCoreID()))
            cpu_us(100)
            vTaskDelete(None)

        xTaskCreatePinnedToCore(creator, "creator", 2048, None, 2, None, 0)
        vTaskDelete(None)

    k = run(app_main, until_ms=20)
    assert not k.findings
    assert log == [("U", 0, 1), ("creator after resume", 300_000, 0), ("U done", 500_000),
                   ("P", 500_000, 1), ("P done", 1_000_000)]


def test_woken_pinned_task_does_not_jump_ahead_of_a_higher_ready_task() -> None:
    """An ISR wakes W (pinned to idle core 1, priority 3) while an unpinned H (priority 4)
    is ready and held off: core 1 runs H first, W when H blocks."""
    log: list[tuple] = []

    def app_main() -> None:
        handles: list = [None]

        def w(_: object) -> None:
            ulTaskNotifyTake(1, portMAX_DELAY)
            log.append(("W", now(), xPortGetCoreID()))
            vTaskDelete(None)

        def h(_: object) -> None:
            log.append(("H", now(), xPortGetCoreID()))
            cpu_us(1000)
            vTaskDelete(None)

        def creator(_: object) -> None:
            xTaskCreatePinnedToCore(w, "W", 2048, None, 3, handles, 1)
            vTaskSuspendAll()
            xTaskCreate(h, "H", 2048, None, 4)  # held off: core 0 is suspended
            current_kernel().raise_interrupt(0, lambda: vTaskNotifyGiveFromISR(handles[0]))
            cpu_us(300)  # the ISR runs at once (interrupts stay on)
            xTaskResumeAll()
            cpu_us(3000)
            vTaskDelete(None)

        xTaskCreatePinnedToCore(creator, "creator", 2048, None, 2, None, 0)
        vTaskDelete(None)

    k = run(app_main, until_ms=20)
    assert not k.findings
    assert log == [("H", 0, 1), ("W", 1_000_000, 1)]


def test_task_woken_under_a_suspended_scheduler_is_blocked_until_resume_all() -> None:
    """vTaskNotifyGiveFromISR on core 0 while core 0's scheduler is suspended puts the pinned
    task on core 0's pending-ready list: eTaskGetState says eBlocked until xTaskResumeAll,
    which readies it and switches to it (it outranks the caller) before the call returns."""
    log: list[tuple] = []

    def app_main() -> None:
        handles: list = [None]

        def waiter(_: object) -> None:
            got = ulTaskNotifyTake(1, portMAX_DELAY)
            log.append(("waiter got", got, now()))
            vTaskDelete(None)

        def main_body(_: object) -> None:
            xTaskCreatePinnedToCore(waiter, "waiter", 2048, None, 6, handles, 0)
            w = handles[0]
            log.append(("before", eTaskGetState(w)))
            vTaskSuspendAll()
            current_kernel().raise_interrupt(0, lambda: vTaskNotifyGiveFromISR(w))
            cpu_us(200)
            log.append(("suspended", eTaskGetState(w), now()))
            r = xTaskResumeAll()
            log.append(("resumed", r, eTaskGetState(w), now()))
            vTaskDelete(None)

        xTaskCreatePinnedToCore(main_body, "m", 2048, None, 3, None, 0)
        vTaskDelete(None)

    k = run(app_main, until_ms=20)
    assert not k.findings
    assert log == [("before", eBlocked), ("suspended", eBlocked, 200_000),
                   ("waiter got", 1, 200_000), ("resumed", 1, eDeleted, 200_000)]


def test_pending_ready_task_on_other_core_state_and_lower_priority() -> None:
    """A lower-priority task readied while the scheduler is suspended becomes eReady at
    xTaskResumeAll (no switch: pdFALSE), and eRunning once the caller blocks."""
    log: list[tuple] = []

    def app_main() -> None:
        handles: list = [None]

        def low(_: object) -> None:
            ulTaskNotifyTake(1, portMAX_DELAY)
            log.append(("low runs", now()))
            vTaskDelete(None)

        def main_body(_: object) -> None:
            xTaskCreatePinnedToCore(low, "low", 2048, None, 2, handles, 0)
            w = handles[0]
            vTaskDelay(1)  # low runs and waits
            vTaskSuspendAll()
            current_kernel().raise_interrupt(0, lambda: vTaskNotifyGiveFromISR(w))
            cpu_us(100)
            log.append(("suspended", eTaskGetState(w)))
            r = xTaskResumeAll()
            log.append(("resumed", r, eTaskGetState(w), eTaskGetState(None)))
            cpu_us(100)
            vTaskDelete(None)

        xTaskCreatePinnedToCore(main_body, "m", 2048, None, 3, None, 0)
        vTaskDelete(None)

    k = run(app_main, until_ms=20)
    assert not k.findings
    assert log == [("suspended", eBlocked), ("resumed", 0, eReady, eRunning),
                   ("low runs", 1_200_000)]


def test_unpinned_task_woken_while_only_the_wakers_core_is_suspended() -> None:
    """An unpinned task may run on core 1, whose scheduler runs: it is readied (eReady, not
    pended), and since it outranks the suspended waker core's task, that core's yield is
    pended and core 1's tick starts it (prvCheckForYieldUsingPrioritySMP asks the waker's core
    first)."""
    log: list[tuple] = []

    def app_main() -> None:
        handles: list = [None]

        def waiter(_: object) -> None:
            ulTaskNotifyTake(1, portMAX_DELAY)
            log.append(("waiter", now(), xPortGetCoreID()))
            vTaskDelete(None)

        def main_body(_: object) -> None:
            vTaskPrioritySet(None, 7)
            xTaskCreate(waiter, "waiter", 2048, None, 6, handles)
            cpu_us(10)
            vTaskPrioritySet(None, 3)
            w = handles[0]
            vTaskSuspendAll()
            current_kernel().raise_interrupt(0, lambda: vTaskNotifyGiveFromISR(w))
            cpu_us(100)
            log.append(("suspended", eTaskGetState(w)))
            cpu_us(2000)
            xTaskResumeAll()
            vTaskDelete(None)

        xTaskCreatePinnedToCore(main_body, "m", 2048, None, 3, None, 0)
        vTaskDelete(None)

    k = run(app_main, until_ms=20)
    assert not k.findings
    assert log == [("suspended", eReady), ("waiter", 1_000_000, 1)]


def test_resume_from_isr_under_a_suspended_scheduler_pends_the_task() -> None:
    """xTaskResumeFromISR while the ISR's core has its scheduler suspended: the task waits on
    the pending-ready list (eBlocked, pdFALSE) and runs when xTaskResumeAll readies it."""
    log: list[tuple] = []

    def app_main() -> None:
        handles: list = [None]

        def sleeper(_: object) -> None:
            vTaskSuspend(None)
            log.append(("sleeper runs", now()))
            vTaskDelete(None)

        def main_body(_: object) -> None:
            xTaskCreatePinnedToCore(sleeper, "sleeper", 2048, None, 6, handles, 0)
            s = handles[0]
            vTaskSuspendAll()
            current_kernel().raise_interrupt(
                0, lambda: log.append(("isr resume", xTaskResumeFromISR(s))))
            cpu_us(100)
            log.append(("suspended", eTaskGetState(s)))
            log.append(("resumed", xTaskResumeAll(), now()))
            vTaskDelete(None)

        xTaskCreatePinnedToCore(main_body, "m", 2048, None, 3, None, 0)
        vTaskDelete(None)

    k = run(app_main, until_ms=5)
    assert not k.findings
    assert log == [("isr resume", 0), ("suspended", eBlocked), ("sleeper runs", 100_000),
                   ("resumed", 1, 100_000)]
