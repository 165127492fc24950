"""ESP-IDF SMP scheduling rules: priorities, affinity, preemption, round robin, ticks."""

from emu.freertos import (
    cpu_us,
    pdFALSE,
    pdMS_TO_TICKS,
    pdTRUE,
    portMAX_DELAY,
    taskYIELD,
    tskNO_AFFINITY,
    ulTaskNotifyTake,
    uxTaskPriorityGet,
    vTaskDelay,
    vTaskDelete,
    vTaskPrioritySet,
    vTaskResume,
    vTaskSuspend,
    xPortGetCoreID,
    xSemaphoreCreateBinary,
    xSemaphoreGive,
    xSemaphoreTake,
    xTaskCreate,
    xTaskCreatePinnedToCore,
    xTaskDelayUntil,
    xTaskGetTickCount,
    xTaskNotifyGive,
)
from emu.kernel import current_kernel

from .conftest import run


def busy(log, name):
    def body(_):
        while True:
            log.append((name, xPortGetCoreID(), current_kernel().now_ns))
            cpu_us(100)
    return body


def test_espidf_example_a_and_c_run_b_starves():
    """A(prio 10, core 0), B(9, core 0), C(8, core 1), all busy: A and C run, B never does."""
    log = []

    def app_main():
        vTaskPrioritySet(None, 20)  # create all three before any of them runs
        xTaskCreatePinnedToCore(busy(log, "A"), "A", 2048, None, 10, None, 0)
        xTaskCreatePinnedToCore(busy(log, "B"), "B", 2048, None, 9, None, 0)
        xTaskCreatePinnedToCore(busy(log, "C"), "C", 2048, None, 8, None, 1)
        vTaskDelete(None)

    k = run(app_main, until_ms=20)
    names = {n for n, _, _ in log}
    assert names == {"A", "C"}
    assert all(c == 0 for n, c, _ in log if n == "A")
    assert all(c == 1 for n, c, _ in log if n == "C")
    assert not k.findings


def test_unpinned_task_runs_on_free_core_and_preempts_current_core_first():
    seen = []

    def app_main():
        def low(_):
            while True:
                cpu_us(50)

        def creator(_):
            cpu_us(1000)
            xTaskCreate(hi, "hi", 2048, None, 5)
            while True:
                cpu_us(50)

        def hi(_):
            seen.append(xPortGetCoreID())
            vTaskDelete(None)
        # both cores busy with priority-2 tasks; core 0's creates an unpinned prio-5 task
        vTaskPrioritySet(None, 20)
        xTaskCreatePinnedToCore(creator, "c0", 2048, None, 2, None, 0)
        xTaskCreatePinnedToCore(low, "l1", 2048, None, 2, None, 1)
        vTaskDelete(None)

    run(app_main, until_ms=5)
    assert seen == [0]  # main runs on core 0: an unpinned task that can preempt either takes it


def test_cross_core_preemption_is_immediate():
    """Giving a semaphore on core 0 wakes a higher-priority task on core 1 at the same instant."""
    times = {}

    def app_main():
        sem = xSemaphoreCreateBinary()

        def waiter(_):
            xSemaphoreTake(sem, portMAX_DELAY)
            times["woke"] = current_kernel().now_ns
            vTaskDelete(None)

        def spinner(_):
            while True:
                cpu_us(1000)

        xTaskCreatePinnedToCore(spinner, "spin1", 2048, None, 1, None, 1)
        xTaskCreatePinnedToCore(waiter, "waiter", 2048, None, 6, None, 1)
        cpu_us(2500)
        times["give"] = current_kernel().now_ns
        xSemaphoreGive(sem)
        vTaskDelete(None)

    run(app_main, until_ms=10)
    assert times["woke"] == times["give"] == 2_500_000


def test_vtaskdelay_mid_tick_wakes_at_next_tick_boundary():
    t = {}

    def app_main():
        cpu_us(300)  # now 0.3 ms, inside tick 0
        vTaskDelay(1)
        t["a"] = current_kernel().now_ns
        cpu_us(999)
        vTaskDelay(2)
        t["b"] = current_kernel().now_ns
        vTaskDelete(None)

    run(app_main)
    assert t == {"a": 1_000_000, "b": 3_000_000}


def test_delay_until_keeps_period_and_overrun_returns_pdfalse_without_blocking():
    out = []

    def app_main():
        last = [xTaskGetTickCount()]
        for cost in (1000, 1000, 7000, 1000, 1000):
            cpu_us(cost)
            before = current_kernel().now_ns
            r = xTaskDelayUntil(last, pdMS_TO_TICKS(5))
            out.append((r, before, current_kernel().now_ns, last[0]))
        vTaskDelete(None)

    run(app_main)
    assert out[0] == (pdTRUE, 1_000_000, 5_000_000, 5)
    assert out[1] == (pdTRUE, 6_000_000, 10_000_000, 10)
    # 7 ms of work from 10 ms ends at 17 ms, past the 15 ms wake: overrun, no block
    assert out[2] == (pdFALSE, 17_000_000, 17_000_000, 15)
    assert out[3] == (pdTRUE, 18_000_000, 20_000_000, 20)


def test_round_robin_among_equal_priorities_at_each_tick():
    log = []

    def app_main():
        vTaskPrioritySet(None, 20)
        xTaskCreatePinnedToCore(busy(log, "X"), "X", 2048, None, 4, None, 0)
        xTaskCreatePinnedToCore(busy(log, "Y"), "Y", 2048, None, 4, None, 0)
        vTaskDelete(None)

    run(app_main, until_ms=6)
    runs = []
    for n, _, t in log:
        if not runs or runs[-1][0] != n:
            runs.append((n, t))
    # each switch happens on a tick boundary, alternating X and Y
    assert [n for n, _ in runs[:6]] == ["X", "Y", "X", "Y", "X", "Y"]
    assert [t for _, t in runs[1:6]] == [1_000_000, 2_000_000, 3_000_000, 4_000_000, 5_000_000]


def test_core1_tick_phase_is_a_choice_point():
    from emu.choice import Strategy

    class Phase(Strategy):
        def choose(self, kind, n, task, index):
            return 400 if kind == "tick_phase" else 0

    def program(log):
        def app_main():
            xTaskCreatePinnedToCore(busy(log, "X"), "X", 2048, None, 4, None, 1)
            xTaskCreatePinnedToCore(busy(log, "Y"), "Y", 2048, None, 4, None, 1)
            vTaskDelete(None)
        return app_main

    def switch_times(strategy):
        log = []
        run(program(log), until_ms=4, strategy=strategy)
        return [t for (a, _, t), (b, _, _) in zip(log[1:], log[:-1], strict=False) if a != b]

    nominal, shifted = switch_times(None), switch_times(Phase())
    assert len(nominal) >= 3 and len(shifted) >= 3
    assert all(t % 1_000_000 == 0 for t in nominal)
    assert all(t % 1_000_000 == 400_000 for t in shifted)


def test_taskyield_switches_to_equal_priority_only():
    log = []

    def app_main():
        def a(_):
            for _ in range(3):
                log.append("a")
                taskYIELD()
            vTaskDelete(None)

        def b(_):
            for _ in range(3):
                log.append("b")
                taskYIELD()
            vTaskDelete(None)
        vTaskPrioritySet(None, 20)
        xTaskCreatePinnedToCore(a, "a", 2048, None, 3, None, 0)
        xTaskCreatePinnedToCore(b, "b", 2048, None, 3, None, 0)
        vTaskDelete(None)

    run(app_main)
    assert "".join(log) == "ababab"


def test_suspend_resume_and_priority_set():
    log = []

    def app_main():
        me = current_kernel().current_task

        def worker(_):
            while True:
                log.append(("w", xTaskGetTickCount()))
                vTaskDelay(1)
        h = [None]
        xTaskCreatePinnedToCore(worker, "w", 2048, None, 2, h, 0)
        vTaskDelay(3)
        vTaskSuspend(h[0])
        n = len(log)
        vTaskDelay(5)
        assert len(log) == n
        vTaskResume(h[0])
        vTaskDelay(2)
        assert len(log) > n
        vTaskPrioritySet(me, 7)
        assert uxTaskPriorityGet(None) == 7
        vTaskDelete(None)

    k = run(app_main, until_ms=30)
    assert not [f for f in k.findings if f.kind != "deadlock"], k.findings


def test_higher_priority_woken_on_same_core_preempts_the_giver():
    order = []

    def app_main():
        def hi(_):
            ulTaskNotifyTake(pdTRUE, portMAX_DELAY)
            order.append("hi")
            vTaskDelete(None)
        h = [None]
        xTaskCreatePinnedToCore(hi, "hi", 2048, None, 5, h, 0)
        order.append("before")
        xTaskNotifyGive(h[0])
        order.append("after")
        vTaskDelete(None)

    run(app_main)
    assert order == ["before", "hi", "after"]


def test_no_affinity_constant_accepted():
    seen = []

    def app_main():
        def t(_):
            seen.append(xPortGetCoreID())
            vTaskDelete(None)
        xTaskCreatePinnedToCore(t, "t", 2048, None, 3, None, tskNO_AFFINITY)
        vTaskDelete(None)

    run(app_main)
    assert seen == [0]
