"""vTaskDelay(portMAX_DELAY) is a finite delay of 0xFFFFFFFF ticks, not a deadlock (§6).

FreeRTOS blocks indefinitely only in waits on objects (INCLUDE_vTaskSuspend); vTaskDelay's
argument is a plain tick count, so `boot_delay_ms=-1` (uint32 4294967295 ms) sleeps ~49.7 days.
"""

from __future__ import annotations

from emu import Kernel
from emu.freertos import (
    portMAX_DELAY,
    vTaskDelay,
    vTaskDelete,
    xSemaphoreCreateBinary,
    xSemaphoreTake,
    xTaskCreatePinnedToCore,
    xTaskGetTickCount,
)


def test_the_longest_delay_is_not_a_deadlock():
    def app_main():
        vTaskDelay(portMAX_DELAY)
        vTaskDelete(None)

    k = Kernel(seed=0)
    k.run(app_main, until_ms=100)
    assert not k.findings and k.now_ns == 100_000_000


def test_the_longest_delay_ends_after_0xffffffff_ticks():
    woke: list[int] = []

    def app_main():
        vTaskDelay(portMAX_DELAY)
        woke.append(xTaskGetTickCount())
        vTaskDelete(None)

    k = Kernel(seed=0)
    k.run(app_main, until_ms=None)
    assert woke == [0xFFFFFFFF] and not k.findings


def test_a_take_with_portmax_delay_still_waits_for_ever():
    def app_main():
        sem = xSemaphoreCreateBinary()

        def waiter(_):
            xSemaphoreTake(sem, portMAX_DELAY)

        xTaskCreatePinnedToCore(waiter, "waiter", 2048, None, 3, None, 1)
        vTaskDelete(None)

    k = Kernel(seed=0)
    k.run(app_main, until_ms=100)
    assert [f.kind for f in k.findings] == ["deadlock"]


def test_boot_delay_minus_one_sleeps_in_setup_without_a_finding(tmp_path):
    from robot.assembly import build_robot
    from tests.config_dirs import key_root
    from world.scenario import parse_scenario
    key_root(tmp_path, "system.cfg", "boot_delay_ms", "-1")
    robot = build_robot(parse_scenario('name = "d"\nduration_ms = 2000\n'), fs_root=tmp_path)
    try:
        robot.run(until_ms=2000)
    finally:
        robot.close()
    assert not [f for f in robot.kernel.findings if f.kind == "deadlock"]
    assert not any("setup done" in line for line in robot.kernel.log)  # still in its delay
