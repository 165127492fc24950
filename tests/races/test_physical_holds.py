"""Timing findings under exploration must be ones the chip could show: the holds a schedule
injects into a task itself are taken off its lateness (nothing on the chip stops a running
high-priority task for a millisecond), while a real overrun is still reported."""

from __future__ import annotations

from emu import Kernel
from emu.detectors import default_detectors
from emu.freertos import (
    cpu_us,
    vTaskDelay,
    vTaskDelete,
    xTaskCreatePinnedToCore,
    xTaskDelayUntil,
    xTaskGetTickCount,
)
from emu.strategies import Perturb


def _periodic(work_us: int, use_delay_until: bool = True):
    def app_main() -> None:
        def control(_: object) -> None:
            last = [xTaskGetTickCount()]
            for _i in range(6):
                cpu_us(work_us)
                if use_delay_until:
                    xTaskDelayUntil(last, 5)
                else:
                    vTaskDelay(5)
            vTaskDelete(None)

        xTaskCreatePinnedToCore(control, "control", 2048, None, 10, None, 1)
        vTaskDelete(None)
    return app_main


class HoldControl(Perturb):
    """Holds every scheduling point of 'control' for ``us`` µs (the pattern the issue saw)."""

    def __init__(self, us: int) -> None:
        super().__init__(())
        self.us = us

    def choose(self, kind: str, n: int, task: object, index: int) -> int:
        if kind == "delay" and getattr(task, "name", None) == "control":
            return min(self.us, n - 1)
        return 0


def _findings(app_main: object, strategy: object, **det: object) -> list:
    k = Kernel(strategy=strategy, monitors=[default_detectors(**det)])
    k.run(app_main, until_ms=40)
    held = sum(t.hold_ns for t in k.tasks if t.name == "control")
    assert (held >= 1_000_000) == isinstance(strategy, HoldControl), held
    return [f for f in k.findings if f.kind == "deadline_overrun"]


def test_holds_on_the_task_itself_make_no_overrun() -> None:
    prog = _periodic(4200)  # 4.2 ms of work in a 5 ms period; a 1 ms hold per period
    assert not _findings(prog, Perturb(()))
    assert not _findings(prog, HoldControl(1000))


def test_holds_on_the_task_itself_make_no_period_miss() -> None:
    prog = _periodic(4200, use_delay_until=False)  # activations 9 ms apart, limit 9.5 ms
    opts = {"deadline": {"periods": {"control": 8.5}}}
    assert not _findings(prog, Perturb(()), **opts)
    assert not _findings(prog, HoldControl(1000), **opts)


def test_a_real_overrun_is_still_reported_with_holds() -> None:
    prog = _periodic(6000)  # 6 ms of work in a 5 ms period
    assert _findings(prog, Perturb(()))
    assert _findings(prog, HoldControl(1000))
