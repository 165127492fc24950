"""A released portMUX cannot be kept from the core spinning on it: the releaser takes it back
at most SPIN_REWIN_LIMIT times in a row, whatever a strategy answers."""

from __future__ import annotations

import pytest

from emu import Kernel
from emu.freertos import (
    cpu_us,
    portENTER_CRITICAL,
    portEXIT_CRITICAL,
    portMUX_INITIALIZER_UNLOCKED,
    vTaskDelay,
    vTaskDelete,
    vTaskPrioritySet,
    xTaskCreatePinnedToCore,
)
from emu.kernel import SPIN_REWIN_LIMIT, current_kernel
from emu.strategies import PCT, Perturb, Random


def _program(sections: int = 1000):
    def app_main() -> None:
        vTaskPrioritySet(None, 20)
        mux = portMUX_INITIALIZER_UNLOCKED()
        waits: list[int] = []
        current_kernel().hw["waits"] = waits

        def hog(_: object) -> None:  # back-to-back critical sections on core 0
            for _i in range(sections):
                portENTER_CRITICAL(mux)
                cpu_us(5)
                portEXIT_CRITICAL(mux)
            vTaskDelete(None)

        def once(_: object) -> None:
            vTaskDelay(1)
            for _i in range(5):
                core = current_kernel().cores[1]
                before = core.spin_total_ns
                portENTER_CRITICAL(mux)
                waits.append(core.spin_total_ns - before)
                portEXIT_CRITICAL(mux)
                cpu_us(17)
            vTaskDelete(None)

        xTaskCreatePinnedToCore(hog, "hog", 2048, None, 10, None, 0)
        xTaskCreatePinnedToCore(once, "once", 2048, None, 3, None, 1)
        vTaskDelete(None)
    return app_main


class AlwaysSpin(Perturb):
    """Answers 1 ("the releaser runs on") at every spin choice."""

    def choose(self, kind: str, n: int, task: object, index: int) -> int:
        return 1 if kind == "spin" else 0


@pytest.mark.parametrize("strategy", [AlwaysSpin(()), PCT(2, 2), PCT(5, 2), PCT(6, 3), Random(3)],
                         ids=["always", "pct2", "pct5", "pct6", "random"])
def test_the_spinner_waits_at_most_two_critical_sections(strategy: object) -> None:
    k = Kernel(strategy=strategy)
    k.run(_program(), until_ms=10)
    waits = k.hw["waits"]
    assert len(waits) == 5 and not k.findings
    bound = (SPIN_REWIN_LIMIT + 1) * 5_000 + 2_000  # the sections it waits out, plus holds
    assert max(waits) <= bound, waits


def test_the_releaser_does_win_once_when_the_strategy_says_so() -> None:
    k = Kernel(strategy=AlwaysSpin(()))
    k.run(_program(), until_ms=10)
    assert any(w > 5_000 for w in k.hw["waits"]), k.hw["waits"]
