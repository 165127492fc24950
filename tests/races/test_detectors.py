"""Unit tests of shared state, detectors, strategies and exploration on tiny programs."""

from __future__ import annotations

from typing import Any

import pytest

from emu.detectors import (
    Accept,
    DetectorSet,
    HappensBefore,
    default_detectors,
    lockdep_set_class,
)
from emu.explore import explore
from emu.freertos import (
    cpu_us,
    portENTER_CRITICAL,
    portENTER_CRITICAL_ISR,
    portEXIT_CRITICAL,
    portEXIT_CRITICAL_ISR,
    portMAX_DELAY,
    portMUX_TYPE,
    vTaskDelay,
    xQueueCreate,
    xQueueReceive,
    xQueueSend,
    xSemaphoreCreateMutex,
    xSemaphoreGive,
    xSemaphoreTake,
)
from emu.kernel import Kernel, current_kernel
from emu.shared import Shared, SharedStruct, shared_field
from emu.strategies import PCT, Perturb, Plan, Random, Replay, delay_ladder, pct_bound
from tests.races.zoo import lost_update
from tests.races.zoo._util import spawn


def _run(app_main: Any, until_ms: float = 10.0, **kw: Any) -> Kernel:
    k = Kernel(strategy=Perturb(()), monitors=[default_detectors(stop="never", **kw)],
               stop_on="never")
    k.run(app_main, until_ms=until_ms)
    return k


def _kinds(k: Kernel) -> list[str]:
    return [f.kind for f in k.findings]


def _two_cores(body0: Any, body1: Any) -> Any:
    def app_main() -> None:
        spawn(lambda _: (body0(), _park()), "t0", 2, 0)
        spawn(lambda _: (body1(), _park()), "t1", 2, 1)
    return app_main


def _park() -> None:
    while True:
        vTaskDelay(1000)


# ---------------------------------------------------------------------- shared state

def test_shared_outside_a_run_is_plain() -> None:
    c = Shared("c", 1)
    c.set(2)
    assert c.get() == 2 and c.peek() == 2


class Motion:
    longitudinal = shared_field(0.0)


def test_shared_field_and_struct_report_call_sites() -> None:
    m = Motion()
    s = SharedStruct("pose", x=0, y=0)

    def w() -> None:
        m.longitudinal = 1.0
        s.update(x=1, y=1)

    def r() -> None:
        cpu_us(10)
        assert m.longitudinal == 1.0
        assert s.snapshot() == {"x": 1, "y": 1}

    k = _run(_two_cores(w, r))
    races = [f for f in k.findings if f.kind == "race"]
    assert {f.data["cell"] for f in races} == {"Motion.longitudinal", "pose.x", "pose.y"}
    assert all(site.startswith("tests/races/test_detectors.py:") for f in races
               for site in f.sites)
    assert s.peek() == {"x": 1, "y": 1}


# ---------------------------------------------------------------------- happens-before

@pytest.mark.parametrize("lock", ["mutex", "mux"])
def test_locked_accesses_do_not_race(lock: str) -> None:
    c = Shared("c", 0)
    objs: dict[str, Any] = {}

    def inc() -> None:
        for _ in range(3):
            if lock == "mutex":
                xSemaphoreTake(objs["m"], portMAX_DELAY)
            else:
                portENTER_CRITICAL(objs["m"])
            c.set(c.get() + 1)
            cpu_us(5)
            if lock == "mutex":
                xSemaphoreGive(objs["m"])
            else:
                portEXIT_CRITICAL(objs["m"])

    def app_main() -> None:
        objs["m"] = xSemaphoreCreateMutex() if lock == "mutex" else portMUX_TYPE()
        _two_cores(inc, inc)()

    k = _run(app_main)
    assert "race" not in _kinds(k) and "lockset" not in _kinds(k)
    assert c.peek() == 6


def test_queue_hand_off_orders_accesses() -> None:
    data = Shared("data", 0)
    q: list[Any] = []

    def app_main() -> None:
        q.append(xQueueCreate(1, 4))

        def prod() -> None:
            data.set(42)
            xQueueSend(q[0], 1, portMAX_DELAY)

        def cons() -> None:
            xQueueReceive(q[0], [0], portMAX_DELAY)
            assert data.get() == 42
        _two_cores(prod, cons)()

    assert "race" not in _kinds(_run(app_main))


@pytest.mark.parametrize(("isr_core", "racy"), [(0, False), (1, True)])
def test_interrupts_off_orders_only_the_own_core(isr_core: int, racy: bool) -> None:
    c = Shared("isr_count", 0)

    def isr() -> None:
        c.set(c.get() + 1)

    def task() -> None:
        mux = portMUX_TYPE()
        for _ in range(3):
            portENTER_CRITICAL(mux)
            c.set(c.get() + 1)
            cpu_us(50)
            portEXIT_CRITICAL(mux)
            vTaskDelay(1)

    def app_main() -> None:
        k = current_kernel()
        for t in (1_020_000, 2_020_000):
            k.raise_interrupt(isr_core, isr, at_ns=t)
        spawn(lambda _: (task(), _park()), "t0", 2, 0)

    assert ("race" in _kinds(_run(app_main))) is racy


def test_isr_taking_the_mux_is_ordered_with_the_other_core() -> None:
    c = Shared("shared_with_isr", 0)
    mux: list[Any] = []

    def isr() -> None:
        portENTER_CRITICAL_ISR(mux[0])
        c.set(c.get() + 1)
        portEXIT_CRITICAL_ISR(mux[0])

    def task() -> None:
        for _ in range(3):
            portENTER_CRITICAL(mux[0])
            c.set(c.get() + 1)
            portEXIT_CRITICAL(mux[0])
            vTaskDelay(1)

    def app_main() -> None:
        mux.append(portMUX_TYPE())
        current_kernel().raise_interrupt(0, isr, at_ns=1_500_000)
        spawn(lambda _: (task(), _park()), "t1", 2, 1)

    assert "race" not in _kinds(_run(app_main))


def test_contended_spinlock_grant_is_an_edge() -> None:
    """The spinning core acquires when granted (not the releaser): no false race."""
    c = Shared("spun", 0)
    mux: list[Any] = []

    def inc() -> None:
        for _ in range(5):
            portENTER_CRITICAL(mux[0])
            c.set(c.get() + 1)
            cpu_us(30)
            portEXIT_CRITICAL(mux[0])

    def app_main() -> None:
        mux.append(portMUX_TYPE())
        _two_cores(inc, inc)()

    for seed in range(20):
        k = Kernel(strategy=Random(seed), monitors=[DetectorSet([HappensBefore()])])
        c.poke(0)
        k.run(app_main, until_ms=5)
        assert not k.findings, k.findings[0]
        assert c.peek() == 10


# ---------------------------------------------------------------------- lock detectors

def test_same_lock_class_twice() -> None:
    def app_main() -> None:
        locks = [lockdep_set_class(xSemaphoreCreateMutex(), "pair") for _ in range(2)]
        xSemaphoreTake(locks[0], portMAX_DELAY)
        xSemaphoreTake(locks[1], portMAX_DELAY)
        _park()

    k = _run(app_main)
    assert "lock_recursion" in _kinds(k)


def test_task_watchdog_fires_at_5_s_naming_the_hog() -> None:
    def app_main() -> None:
        spawn(lambda _: [cpu_us(1000) for _ in iter(int, 1)], "hog", 3, 0)

    k = Kernel(strategy=None, monitors=[default_detectors()])
    k.run(app_main, until_ms=8000)
    f = k.failed
    assert f is not None and f.kind == "task_wdt" and f.task == "hog"
    assert 5000 <= f.time_ns / 1e6 <= 5001


def test_interrupt_watchdog() -> None:
    def app_main() -> None:
        mux = portMUX_TYPE()
        portENTER_CRITICAL(mux)
        cpu_us(400_000)
        portEXIT_CRITICAL(mux)
        _park()

    k = Kernel(strategy=None, monitors=[default_detectors()])
    k.run(app_main, until_ms=1000)
    assert k.failed is not None and k.failed.kind == "int_wdt"


def test_detectors_can_be_disabled_and_findings_accepted() -> None:
    app = lost_update.buggy
    assert "race" in _kinds(_run(app, 16))
    assert "race" not in _kinds(_run(app, 16, disable=["race"]))
    k = _run(app, 16, accept=[Accept("race", "tests/races/zoo/lost_update.py:*")])
    assert "race" not in _kinds(k)
    with pytest.raises(ValueError, match="unknown detector"):
        default_detectors(disable=["nope"])


def test_period_check_catches_a_late_vtaskdelay_loop() -> None:
    def app_main() -> None:
        def periodic(_: Any) -> None:
            for i in range(5):
                cpu_us(3000 if i == 3 else 100)
                vTaskDelay(2)
            _park()
        spawn(periodic, "ctl", 3, 1)

    k = _run(app_main, 20, deadline={"periods": {"ctl": 2.5}})
    assert any(f.kind == "deadline_overrun" and f.task == "ctl" for f in k.findings)


# ---------------------------------------------------------------------- strategies

def test_perturb_clips_and_records_hits() -> None:
    s = Perturb([(0, 5000)])
    assert s.choose("order", 2, None, 0) == 1 and s.hits == [(0, "order", 1)]
    assert s.choose("delay", 1001, None, 1) == 0


def test_replay_strategy_follows_a_log_and_notes_divergence() -> None:
    k = Kernel(strategy=Random(3), monitors=[])
    k.run(lost_update.buggy, until_ms=16)
    r = Replay(k.choice_log, max_delay_us=1000)
    k2 = Kernel(strategy=r)
    k2.run(lost_update.buggy, until_ms=16)
    r.verify()
    assert k2.event_hash() == k.event_hash()
    bad = Replay([(0, "order", 1)])
    assert bad.choose("delay", 1001, None, 0) == 0 and bad.diverged


def test_a_plan_replays_any_strategy_by_point() -> None:
    rec = Plan((), under=Random(3))
    k = Kernel(strategy=rec)
    k.run(lost_update.buggy, until_ms=16)
    assert len(rec.log) == len(k.choice_log) > 0
    again = Plan(rec.log, strict=True)
    k2 = Kernel(strategy=again)
    k2.run(lost_update.buggy, until_ms=16)
    again.verify()
    assert k2.event_hash() == k.event_hash() and again.log == rec.log


def test_pct_draws_depth_minus_one_change_points() -> None:
    p = PCT(7, depth=3, k=50)
    assert len(p.change_points) == 2 and all(0 <= i < 50 for i in p.change_points)
    assert delay_ladder(1000)[-1] == 1000 and len(delay_ladder(1000)) == 11
    assert pct_bound(3, 50, 2) == pytest.approx(1 / (3 * 50 * 11))


def test_parallel_exploration_gives_the_serial_result() -> None:
    kw: dict[str, Any] = {"runs": 300, "until_ms": lost_update.UNTIL_MS,
                          "check": lost_update.check, "detectors": None}
    serial = explore(lost_update.buggy, **kw)
    parallel = explore(lost_update.buggy, jobs=2, **kw)
    assert serial.runs == parallel.runs and serial.plan == parallel.plan
