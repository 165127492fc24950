"""The kernel's inline recording writes the very bytes the Recorder's hook methods write.

A Recorder with ``inline=True`` (the default) has the kernel write the words of the hottest
events itself (``emu.hooks.INLINE``); ``inline=False`` takes the same events through the hook
methods. The two must give byte-identical files for every kind of record, in every case the
hook methods handle (first sight of a task, object or string, a priority change, unhashable
objects, chunk boundaries, a restart, other monitors attached before or after).
"""

from __future__ import annotations

from typing import Any

import pytest

from emu import Kernel
from emu.detectors import default_detectors
from emu.freertos import (
    cpu_us,
    esp_restart,
    portENTER_CRITICAL,
    portEXIT_CRITICAL,
    portMAX_DELAY,
    portMUX_TYPE,
    ulTaskNotifyTake,
    vTaskDelay,
    vTaskPrioritySet,
    vTaskResume,
    vTaskSuspend,
    xEventGroupClearBits,
    xEventGroupCreate,
    xEventGroupSetBits,
    xEventGroupWaitBits,
    xQueueCreate,
    xQueueOverwrite,
    xQueuePeek,
    xQueueReceive,
    xSemaphoreCreateMutex,
    xSemaphoreCreateRecursiveMutex,
    xSemaphoreGive,
    xSemaphoreGiveRecursive,
    xSemaphoreTake,
    xSemaphoreTakeRecursive,
    xTaskCreatePinnedToCore,
    xTaskNotifyGive,
    xTaskNotifyWait,
)
from emu.hooks import INLINE, HookTable
from emu.kernel import current_kernel
from emu.timers import xTimerCreate, xTimerStart
from emu.trace import Recorder, markers
from emu.trace import format as F
from emu.trace.demo import app_main as demo
from tests.trace import programs as P


def _isr() -> None:
    """An interrupt handler with a range of its own."""
    markers.begin("isr work")
    markers.end("isr work")


def every_kind() -> None:
    """One of each recorded thing: notify, event groups, timers, suspend, queues, recursive
    and inherited mutexes, ISRs, critical sections, I/O waits on odd objects, markers."""
    m = xSemaphoreCreateMutex()
    rm = xSemaphoreCreateRecursiveMutex()
    q = xQueueCreate(1, 0)
    eg = xEventGroupCreate()
    mux = portMUX_TYPE("mux")
    box: list[Any] = [None]
    handles: list[Any] = [None, None]

    def low(_: object) -> None:
        n = 0
        while True:
            xSemaphoreTake(m, portMAX_DELAY)
            k = current_kernel()
            k.block_ns(150_000, "i2c", ["unhashable", n])  # an object a dict cannot key
            k.block_ns(80_000, "spi", None)
            cpu_us(200)
            xSemaphoreGive(m)
            xTaskNotifyGive(handles[1])
            xEventGroupSetBits(eg, 1 << (n % 3))
            xQueueOverwrite(q, n)
            n += 1
            markers.counter("n", n)
            markers.instant("tick", n=n)
            vTaskDelay(1)

    def high(_: object) -> None:
        while True:
            ulTaskNotifyTake(1, 5)
            xSemaphoreTake(m, 2)  # times out now and then: inheritance rolled back
            if current_kernel().current_task.held:
                xSemaphoreGive(m)
            xEventGroupWaitBits(eg, 0b11, 1, 0, 3)
            xEventGroupClearBits(eg, 0b100)
            xQueuePeek(q, box, 0)
            xQueueReceive(q, box, 1)
            with markers.span("step", depth=box[0]):
                cpu_us(100)
            markers.signal("duty", (box[0] or 0) * 0.5)
            portENTER_CRITICAL(mux)
            cpu_us(5)
            portEXIT_CRITICAL(mux)
            vTaskDelay(2)

    def other(_: object) -> None:
        n = 0
        while True:
            xSemaphoreTakeRecursive(rm, portMAX_DELAY)
            xSemaphoreTakeRecursive(rm, portMAX_DELAY)
            xSemaphoreGiveRecursive(rm)
            xSemaphoreGiveRecursive(rm)
            xTaskNotifyWait(0, 0xFFFFFFFF, box, 3)
            n += 1
            if n == 4:
                vTaskSuspend(handles[0])
            if n == 6:
                vTaskResume(handles[0])
            if n in (8, 11):
                vTaskPrioritySet(None, 3 if n == 11 else 4)  # PRIO records at the next switch
            portENTER_CRITICAL(mux)
            portEXIT_CRITICAL(mux)
            if n == 14:
                esp_restart()
            k = current_kernel()
            k.raise_interrupt(0, _isr, name="gpio")
            vTaskDelay(3)

    def on_timer(_t: Any) -> None:
        markers.instant("timer")

    xTaskCreatePinnedToCore(low, "low", 2048, None, 2, handles, 0)
    out: list[Any] = [None]
    xTaskCreatePinnedToCore(high, "high", 2048, None, 5, out, 1)
    handles[1] = out[0]
    xTaskCreatePinnedToCore(other, "other", 2048, None, 3, None, 1)
    xTimerStart(xTimerCreate("tmr", 7, 1, None, on_timer), 0)


def _record(prog: Any, until: float, inline: bool, order: str = "alone",
            chunk_words: int = 1 << 15) -> bytes:
    rec = Recorder(inline=inline, chunk_words=chunk_words, threaded=False)
    others = [default_detectors(stop="never")] if order != "alone" else []
    monitors = [rec, *others] if order == "first" else [*others, rec]
    k = Kernel(seed=3, monitors=monitors, stop_on="never")
    k.run(prog, until_ms=until)
    rec.close()
    k.close()
    return rec._out.getvalue()


@pytest.mark.parametrize("prog,until", [(every_kind, 120), (demo, 300), (P.small_known, 40),
                                        (P.designed_locks, 60)],
                         ids=["every_kind", "demo", "small_known", "designed_locks"])
@pytest.mark.parametrize("order", ["alone", "first", "last"])
def test_inline_and_hook_recording_write_the_same_bytes(prog, until, order):
    """With detectors attached, the kernel records an event before any monitor sees it, so a
    finding a detector reports on it follows it, wherever the recorder is in the list (the
    hook path gives that order only with the recorder first)."""
    inline = _record(prog, until, True, order)
    assert inline == _record(prog, until, False, "alone" if order == "alone" else "first")
    assert len(inline) > 600


def test_the_same_bytes_across_many_small_chunks():
    assert _record(every_kind, 80, True, chunk_words=64) == \
        _record(every_kind, 80, False, chunk_words=64)


def test_every_kind_of_record_is_exercised():
    """The program above does reach every inline path (else the byte test proves little)."""
    rec = Recorder(threaded=False)
    k = Kernel(seed=3, monitors=[rec], stop_on="never")
    k.run(every_kind, until_ms=120)
    trace = rec.close()
    k.close()
    codes = {ev[0] for ev in trace.events()}
    assert {F.SWITCH, F.STATE, F.API, F.WAKE, F.CRIT, F.ISR, F.EVENT, F.PRIO, F.START} <= codes
    kinds = {ev[3] for ev in trace.events() if ev[0] == F.EVENT}
    assert {"marker", "counter", "range", "signal"} <= kinds
    assert trace.boots == 2  # the restart
    assert any(o.name.startswith("list") or o.kind == "list" for o in trace.objects)


def test_a_second_recorder_takes_the_hook_path_and_records_the_same():
    """(Not compared as bytes: marshal marks the field dicts the two recorders share.)"""
    a, b = Recorder(threaded=False), Recorder(threaded=False)
    k = Kernel(seed=3, monitors=[a, b], stop_on="never")
    assert k._rec is a
    k.run(every_kind, until_ms=60)
    ta, tb = a.close(), b.close()
    k.close()
    assert list(ta.events()) == list(tb.events())
    assert ta.strings == tb.strings and ta.tasks == tb.tasks
    assert [(o.kind, o.name) for o in ta.objects] == [(o.kind, o.name) for o in tb.objects]
    assert ta.n_words == tb.n_words > 1000


def test_the_inline_recorder_is_left_out_of_the_inline_hooks_only():
    rec, other = Recorder(), Recorder(inline=False)
    h = HookTable((rec, other), inline=rec)
    for name in INLINE:
        assert all(getattr(f, "__self__", None) is not rec for f in getattr(h, name)), name
        assert any(getattr(f, "__self__", None) is other for f in getattr(h, name)), name
    assert [f.__self__ for f in h.on_start] == [rec, other]
    assert [f.__self__ for f in h.task_create] == [rec, other]


def _robot_bytes(until_ms: float, inline: bool, summary: bool = False) -> bytes:
    from robot.assembly import build_robot
    from robot.run_summary import RunSummary
    rec = Recorder(inline=inline, threaded=False, chunk_words=4096)
    robot = build_robot(monitors=[RunSummary(), rec] if summary else [rec])
    robot.run(until_ms=until_ms)
    assert robot.kernel.now_ns == until_ms * 1_000_000
    rec.close()
    robot.close()
    return rec._out.getvalue()


def test_the_robot_records_the_same_bytes_inline():
    """The assembled robot: bus segments, PWM and motor events, Serial lines, the firmware's
    locks and tasks, with many chunk boundaries."""
    inline = _robot_bytes(2500, True)
    assert inline == _robot_bytes(2500, False)
    assert len(inline) > 20_000


@pytest.mark.slow
def test_a_long_robot_run_records_the_same_bytes_inline():
    """The default scenario's 24 s with the run summary attached, as ``bugbot-emu run``."""
    assert _robot_bytes(24_000, True, summary=True) == _robot_bytes(24_000, False, summary=True)


def test_findings_follow_the_event_they_are_about_wherever_the_recorder_is():
    """The demo's deadline overruns: the detectors' findings come right after the "overrun"
    event, with the recorder first or last in the monitor list."""
    from emu.trace.reader import Trace
    for order in ("first", "last"):
        events = list(Trace.from_bytes(_record(demo, 300, True, order)).events())
        at = [i for i, ev in enumerate(events) if ev[0] == F.FINDING]
        assert len(at) >= 10
        assert all(events[i - 1][0] in (F.EVENT, F.FINDING) for i in at)


def test_a_subclass_overriding_an_inline_hook_is_called():
    """The kernel writes the words itself only for the Recorder's own methods."""
    class NoCrit(Recorder):
        def crit(self, *args: Any) -> None:
            self.dropped = getattr(self, "dropped", 0) + 1

    rec = NoCrit(threaded=False)
    assert not rec.records_inline and Recorder().records_inline
    k = Kernel(seed=3, monitors=[rec], stop_on="never")
    assert k._rec is None
    k.run(every_kind, until_ms=40)
    trace = rec.close()
    k.close()
    assert rec.dropped > 10
    assert not any(ev[0] == F.CRIT for ev in trace.events())
