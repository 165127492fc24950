"""The task and interrupt watchdogs: a starved IDLE0 or a long critical section panics and reboots
with the chip's report; CPU1's idle, short sections and I/O waits do not."""

from __future__ import annotations

import pytest

from emu.freertos import (
    portENTER_CRITICAL,
    portEXIT_CRITICAL,
    portMAX_DELAY,
    portMUX_TYPE,
    vTaskDelay,
    xTaskCreatePinnedToCore,
)
from emu.kernel import Kernel, current_kernel
from emu.net import NetEndpoint
from emu.watchdog import (
    CHECK_NS,
    IWDT_TIMEOUT_NS,
    TWDT_TIMEOUT_NS,
    Watchdogs,
    esp_task_wdt_add,
    esp_task_wdt_reset,
    install_watchdogs,
)

MS = 1_000_000


def _idle_forever() -> None:
    while True:
        vTaskDelay(1000)


def _boot_with(task_fn, core: int, prio: int = 5):
    """A program whose main task starts ``task_fn`` on ``core`` once, in the first boot only."""
    def app_main() -> None:
        if current_kernel().boot_count == 0:
            xTaskCreatePinnedToCore(task_fn, "hog", 4096, None, prio, None, core)
        _idle_forever()
    return app_main


def _run(app_main, until_ms: float) -> tuple[Kernel, Watchdogs]:
    k = Kernel(seed=0, stop_on="never")
    w = install_watchdogs(k)
    k.run(app_main, until_ms=until_ms)
    assert not [f for f in k.findings if f.kind in ("crash", "misuse")], k.findings
    return k, w


def _lines_after(k: Kernel, first: str) -> list[str]:
    i = next(i for i, line in enumerate(k.log) if first in line)
    return k.log[i:]


def _hog(ms: int):
    def fn(_arg) -> None:
        current_kernel().cpu_ns(ms * MS)
        _idle_forever()
    return fn


def test_a_starved_idle0_gets_the_task_watchdog_report_and_a_reboot() -> None:
    k, w = _run(_boot_with(_hog(7000), core=0), 8000)
    (t, kind, _), = w.stats.panics
    assert kind == "task_wdt_panic"
    # the hog started at ~0: the watchdog fires 5 s after its last restart, at a check
    assert TWDT_TIMEOUT_NS <= t <= TWDT_TIMEOUT_NS + 2 * CHECK_NS
    ms = t // MS
    assert _lines_after(k, "task_wdt: Task watchdog") == [
        f"E ({ms}) task_wdt: Task watchdog got triggered. The following tasks/users did not "
        "reset the watchdog in time:",
        f"E ({ms}) task_wdt:  - IDLE0 (CPU 0)",
        f"E ({ms}) task_wdt: Tasks currently running:",
        f"E ({ms}) task_wdt: CPU 0: hog",
        f"E ({ms}) task_wdt: CPU 1: IDLE1",
        f"E ({ms}) task_wdt: Aborting.",
        "Rebooting...",
        "ets Jun  8 2016 00:22:57",
        "rst:0xc (RTC_SW_CPU_RST),boot:0x8 (SPI_FAST_FLASH_BOOT)",
    ]
    assert k.boot_count == 1
    f, = [f for f in k.findings if f.kind == "task_wdt_panic"]
    assert "IDLE0" in f.message and f.tasks[0] == "hog"
    # the new boot runs normally: no second panic in the 3 s it had
    assert len(w.stats.panics) == 1


def test_cpu1_idle_is_not_watched() -> None:
    _, w = _run(_boot_with(_hog(7000), core=1), 8000)
    assert w.stats.panics == []


def test_a_400_ms_critical_section_gets_the_interrupt_watchdog_panic_and_a_reboot() -> None:
    mux = portMUX_TYPE("long section")
    began: list[int] = []

    def long_section(_arg) -> None:
        vTaskDelay(50)
        portENTER_CRITICAL(mux)
        began.append(current_kernel().now_ns)
        current_kernel().cpu_ns(400 * MS)
        portEXIT_CRITICAL(mux)
        _idle_forever()
    k, w = _run(_boot_with(long_section, core=1), 1000)
    (t, kind, _), = w.stats.panics
    assert kind == "int_wdt_panic" and t == began[0] + IWDT_TIMEOUT_NS
    assert _lines_after(k, "Guru Meditation") == [
        "Guru Meditation Error: Core  1 panic'ed (Interrupt wdt timeout on CPU1).",
        "Rebooting...",
        "ets Jun  8 2016 00:22:57",
        "rst:0xc (RTC_SW_CPU_RST),boot:0x8 (SPI_FAST_FLASH_BOOT)",
    ]
    f, = [f for f in k.findings if f.kind == "int_wdt_panic"]
    assert "long section" in f.message and f.core == 1 and f.tasks == ("hog",)
    assert k.boot_count == 1


def test_short_critical_sections_are_fine() -> None:
    mux = portMUX_TYPE("short")

    def worker(_arg) -> None:
        k = current_kernel()
        for _ in range(40):
            portENTER_CRITICAL(mux)
            k.cpu_ns(250 * MS)  # under 300 ms
            portEXIT_CRITICAL(mux)
            vTaskDelay(1)
        _idle_forever()
    _, w = _run(_boot_with(worker, core=1), 12_000)
    assert w.stats.panics == [] and w.stats.checks >= 110


def test_io_waits_feed_the_task_watchdog() -> None:
    # core 0 computes 200 ms, then waits 1 ms for I/O, and nothing else happens meanwhile: the
    # kernel's I/O fast path idles the core without dispatching IDLE0, which must still count
    # as the idle hook having run (the checks rarely land inside a 1 ms wait)
    def io_bound(_arg) -> None:
        k = current_kernel()
        while True:
            k.cpu_ns(200 * MS)
            k.block_ns(MS, "io")

    def app_main() -> None:
        xTaskCreatePinnedToCore(io_bound, "io_bound", 4096, None, 5, None, 0)
        vTaskDelay(portMAX_DELAY)  # nothing else wakes: most waits take the fast path
    _, w = _run(app_main, 12_000)
    assert w.stats.panics == [] and w.stats.checks >= 110


def test_a_subscribed_task_that_never_resets_is_named() -> None:
    def subscriber(_arg) -> None:
        assert esp_task_wdt_add() == 0
        for _ in range(3):  # resets for 3 s, then stops
            vTaskDelay(1000)
            assert esp_task_wdt_reset() == 0
        _idle_forever()
    k, w = _run(_boot_with(subscriber, core=1, prio=3), 9000)
    (t, kind, _), = w.stats.panics
    assert 8000 * MS <= t <= 8000 * MS + 2 * CHECK_NS
    assert f"E ({t // MS}) task_wdt:  - hog (CPU 1)" in k.log
    assert f"E ({t // MS}) task_wdt:  - IDLE0 (CPU 0)" not in k.log


def _watched_net() -> tuple[Kernel, Watchdogs, NetEndpoint]:
    """A kernel with the watchdogs installed and a network endpoint as its board's."""
    k = Kernel(seed=0, stop_on="never")
    w = install_watchdogs(k)
    net = NetEndpoint(k)
    k.hw["net"] = net
    return k, w, net


def test_an_async_tcp_handler_running_over_5_s_trips_it() -> None:
    k, _, net = _watched_net()

    def handler(kind, client, data) -> None:
        if kind == "data":
            current_kernel().cpu_ns(6000 * MS)  # a WebSocket callback that hangs

    def app_main() -> None:
        if current_kernel().boot_count == 0:
            net.start_server(handler)
        _idle_forever()
    net.connect(1, at_ms=10)
    net.inject(b"x", 1, at_ms=100)
    k.run(app_main, until_ms=6000)
    assert any(line.endswith("task_wdt:  - async_tcp (CPU 1)") for line in k.log), k.log
    assert any(line.endswith("task_wdt: CPU 1: async_tcp") for line in k.log)
    # a quick handler is unsubscribed again before the watchdog could look
    k2, w2, net2 = _watched_net()

    def app2() -> None:
        net2.start_server(lambda *a: current_kernel().cpu_ns(MS))
        _idle_forever()
    for i in range(50):
        net2.inject(b"y", 1, at_ms=10 + 100 * i)
    net2.connect(1, at_ms=5)
    k2.run(app2, until_ms=8000)
    assert w2.stats.panics == [] and [u.name for u in w2.users] == ["IDLE0"]


def test_bad_settings_are_refused() -> None:
    with pytest.raises(ValueError, match="check period"):
        Watchdogs(Kernel(), check_ns=400 * MS)
    with pytest.raises(ValueError, match="positive"):
        Watchdogs(Kernel(), twdt_timeout_ns=0)


@pytest.mark.parametrize("handler_ms,trips", [(4900, False), (5050, True)])
def test_the_5_s_limit_of_a_subscribed_handler_is_exact(handler_ms: int, trips: bool) -> None:
    k, w, net = _watched_net()
    began: list[int] = []

    def handler(kind, client, data) -> None:
        if kind == "data":
            began.append(current_kernel().now_ns)
            vTaskDelay(handler_ms)  # a callback waiting (as CameraService's suspend does)

    def app_main() -> None:
        if current_kernel().boot_count == 0:
            net.start_server(handler)
        _idle_forever()
    net.connect(1, at_ms=10)
    net.inject(b"x", 1, at_ms=1234)
    k.run(app_main, until_ms=7000)
    if trips:
        (t, kind, _), = w.stats.panics
        # subscribed just before the handler began (its event's wake-up): 5 s from there
        assert kind == "task_wdt_panic" and 0 <= began[0] + TWDT_TIMEOUT_NS - t < MS
    else:
        assert w.stats.panics == []
