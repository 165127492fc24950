"""Critical sections and spinning, scheduler suspension, software timers, esp_timer, ISRs."""

from emu.freertos import (
    cpu_us,
    esp_timer_create,
    esp_timer_get_time,
    esp_timer_start_once,
    esp_timer_start_periodic,
    esp_timer_stop,
    pdFALSE,
    pdTRUE,
    portENTER_CRITICAL,
    portEXIT_CRITICAL,
    portMAX_DELAY,
    portMUX_INITIALIZER_UNLOCKED,
    portYIELD_FROM_ISR,
    vTaskDelay,
    vTaskDelete,
    vTaskPrioritySet,
    vTaskSuspendAll,
    xSemaphoreCreateBinary,
    xSemaphoreGiveFromISR,
    xSemaphoreTake,
    xTaskCreatePinnedToCore,
    xTaskResumeAll,
    xTimerChangePeriod,
    xTimerCreate,
    xTimerStart,
    xTimerStop,
)
from emu.kernel import current_kernel

from .conftest import run


def now():
    return current_kernel().now_ns


def test_other_core_spins_on_held_mux_and_spin_time_is_counted():
    t = {}

    def app_main():
        mux = portMUX_INITIALIZER_UNLOCKED()

        def holder(_):
            portENTER_CRITICAL(mux)
            cpu_us(400)
            portEXIT_CRITICAL(mux)
            t["released"] = now()
            vTaskDelete(None)

        def spinner(_):
            cpu_us(100)
            portENTER_CRITICAL(mux)
            t["entered"] = now()
            portEXIT_CRITICAL(mux)
            vTaskDelete(None)
        vTaskPrioritySet(None, 20)
        xTaskCreatePinnedToCore(holder, "h", 2048, None, 5, None, 0)
        xTaskCreatePinnedToCore(spinner, "s", 2048, None, 5, None, 1)
        vTaskDelete(None)

    k = run(app_main)
    assert t == {"released": 400_000, "entered": 400_000}
    assert k.cores[1].spin_total_ns == 300_000


def test_critical_section_defers_preemption_on_its_core():
    order = []

    def app_main():
        mux = portMUX_INITIALIZER_UNLOCKED()

        def hi(_):
            vTaskDelay(1)
            order.append(("hi", now()))
            vTaskDelete(None)
        xTaskCreatePinnedToCore(hi, "hi", 2048, None, 9, None, 0)
        portENTER_CRITICAL(mux)
        cpu_us(1500)  # the tick at 1 ms that wakes hi is held off
        order.append(("crit_end", now()))
        portEXIT_CRITICAL(mux)
        order.append(("after", now()))
        vTaskDelete(None)

    run(app_main)
    assert order == [("crit_end", 1_500_000), ("hi", 1_500_000), ("after", 1_500_000)]


def test_nested_critical_sections_on_one_core():
    def app_main():
        mux = portMUX_INITIALIZER_UNLOCKED()
        portENTER_CRITICAL(mux)
        portENTER_CRITICAL(mux)
        portEXIT_CRITICAL(mux)
        assert current_kernel().cores[0].crit == 1
        portEXIT_CRITICAL(mux)
        assert current_kernel().cores[0].crit == 0
        vTaskDelete(None)

    k = run(app_main)
    assert not k.findings


def test_portmux_initializer_gives_a_fresh_lock_each_time():
    def app_main():
        assert portMUX_INITIALIZER_UNLOCKED() is not portMUX_INITIALIZER_UNLOCKED()
        vTaskDelete(None)

    assert not run(app_main).findings


def test_suspend_all_defers_switch_on_calling_core():
    order = []

    def app_main():
        def hi(_):
            order.append("hi")
            vTaskDelete(None)
        vTaskSuspendAll()
        xTaskCreatePinnedToCore(hi, "hi", 2048, None, 9, None, 0)
        order.append("still main")
        r = xTaskResumeAll()
        order.append(("resumed", r))
        vTaskDelete(None)

    run(app_main)
    assert order == ["still main", "hi", ("resumed", pdTRUE)]


def test_software_timer_periodic_and_one_shot_run_in_timer_task():
    fired = []

    def app_main():
        def cb(tmr):
            fired.append((tmr.name, now(), current_kernel().current_task.name))
        per = xTimerCreate("per", 3, pdTRUE, None, cb)
        one = xTimerCreate("one", 5, pdFALSE, None, cb)
        xTimerStart(per, 0)
        xTimerStart(one, 0)
        vTaskDelay(10)
        xTimerChangePeriod(per, 4, 0)  # restarts from now (10 ms)
        vTaskDelay(9)
        xTimerStop(per, 0)
        vTaskDelay(10)
        vTaskDelete(None)

    run(app_main, until_ms=40)
    assert [(n, t) for n, t, _ in fired] == [
        ("per", 3_000_000), ("one", 5_000_000), ("per", 6_000_000), ("per", 9_000_000),
        ("per", 14_000_000), ("per", 18_000_000)]
    assert {task for _, _, task in fired} == {"Tmr Svc"}


def test_esp_timer_one_shot_periodic_and_stop():
    fired = []

    def app_main():
        def cb(arg):
            fired.append((arg, esp_timer_get_time(), current_kernel().current_task.name))
        a = esp_timer_create({"callback": cb, "arg": "once", "name": "a"})
        b = esp_timer_create({"callback": cb, "arg": "per", "name": "b"})
        esp_timer_start_once(a, 1500)
        esp_timer_start_periodic(b, 2500)
        vTaskDelay(8)
        esp_timer_stop(b)
        vTaskDelay(10)
        vTaskDelete(None)

    run(app_main, until_ms=30)
    assert [(a, t) for a, t, _ in fired] == [("once", 1500), ("per", 2500), ("per", 5000),
                                             ("per", 7500)]
    assert {n for _, _, n in fired} == {"esp_timer"}


def test_isr_gives_semaphore_and_yields_to_woken_task():
    got = []

    def app_main():
        k = current_kernel()
        sem = xSemaphoreCreateBinary()

        def isr():
            woken = [pdFALSE]
            xSemaphoreGiveFromISR(sem, woken)
            portYIELD_FROM_ISR(woken[0])

        def handler(_):
            xSemaphoreTake(sem, portMAX_DELAY)
            got.append(now())
            vTaskDelete(None)

        def busy(_):
            while True:
                cpu_us(1000)
        xTaskCreatePinnedToCore(busy, "busy", 2048, None, 2, None, 1)
        xTaskCreatePinnedToCore(handler, "handler", 2048, None, 6, None, 1)
        k.raise_interrupt(1, isr, at_ns=1_234_000)
        vTaskDelete(None)

    run(app_main, until_ms=5)
    assert got == [1_234_000]


def test_cpu_cost_resumes_with_remaining_after_preemption():
    t = {}

    def app_main():
        def hi(_):
            vTaskDelay(1)
            cpu_us(300)
            vTaskDelete(None)
        xTaskCreatePinnedToCore(hi, "hi", 2048, None, 5, None, 0)
        cpu_us(2000)
        t["end"] = now()
        vTaskDelete(None)

    run(app_main)
    assert t["end"] == 2_300_000
