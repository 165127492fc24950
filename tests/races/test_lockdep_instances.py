"""Lockdep on lock instances: locks created at one site, wrapper classes, named lock classes."""

from __future__ import annotations

from typing import Any

import pytest

from emu.detectors import DetectorSet, Lockdep, default_detectors, lockdep_set_class
from emu.explore import explore
from emu.freertos import (
    cpu_us,
    portENTER_CRITICAL,
    portEXIT_CRITICAL,
    portMAX_DELAY,
    portMUX_TYPE,
    vTaskDelay,
    xSemaphoreCreateBinary,
    xSemaphoreCreateMutex,
    xSemaphoreCreateRecursiveMutex,
    xSemaphoreGive,
    xSemaphoreGiveRecursive,
    xSemaphoreTake,
    xSemaphoreTakeRecursive,
)
from emu.kernel import Kernel, current_kernel
from emu.strategies import Perturb
from tests.races.zoo._util import spawn

UNTIL_MS = 10.0


def _run(app_main: Any, until_ms: float = UNTIL_MS) -> Kernel:
    k = Kernel(strategy=Perturb(()), monitors=[default_detectors(stop="never")],
               stop_on="never")
    k.run(app_main, until_ms=until_ms)
    return k


def _kinds(k: Kernel) -> list[str]:
    return [f.kind for f in k.findings]


def _park() -> None:
    while True:
        vTaskDelay(1000)


def _nester(pairs: list[tuple[Any, Any]], lock: Any, unlock: Any, offset_us: int) -> Any:
    """A task body: each tick, after ``offset_us``, take each pair's first then second lock."""
    def body(_: Any) -> None:
        while True:
            vTaskDelay(1)
            cpu_us(offset_us)
            for first, second in pairs:
                lock(first)
                cpu_us(20)
                lock(second)
                cpu_us(20)
                unlock(second)
                unlock(first)
    return body


def _take(m: Any) -> None:
    xSemaphoreTake(m, portMAX_DELAY)


def _three_tasks(a: Any, b: Any, c: Any, cycle: bool, lock: Any, unlock: Any) -> None:
    """a->b and b->c on two tasks; a third takes c->a (a cycle) or a->c (consistent)."""
    third = (c, a) if cycle else (a, c)
    spawn(_nester([(a, b)], lock, unlock, 0), "t1", 3, 0)
    spawn(_nester([(b, c)], lock, unlock, 200), "t2", 2, 1)
    spawn(_nester([third], lock, unlock, 400), "t3", 4, 0)


# ---------------------------------------------------------------------- created on one line

def _one_line(cycle: bool) -> None:
    a, b, c = [xSemaphoreCreateMutex() for _ in range(3)]  # three instances, one site
    _three_tasks(a, b, c, cycle, _take, xSemaphoreGive)


def one_line_consistent() -> None:
    _one_line(cycle=False)


def one_line_cycle() -> None:
    _one_line(cycle=True)


def test_one_line_instances_in_a_consistent_order_are_clean_over_1000_schedules() -> None:
    r = explore(one_line_consistent, runs=1000, until_ms=UNTIL_MS)
    assert not r.failed, r.finding
    assert r.runs == 1000


def test_one_line_instances_in_a_cycle_are_a_lock_order_inversion() -> None:
    r = explore(one_line_cycle, runs=1000, until_ms=UNTIL_MS)
    assert r.failed and r.finding is not None
    f = r.finding
    assert f.kind == "lock_order", f
    assert r.runs == 1  # the nominal schedule already takes all three orders
    assert len(f.data["cycle"]) == 3 and len(set(f.data["cycle"])) == 3  # three instances
    assert len(set(f.data["classes"])) == 1  # of one class (one creation site)
    assert "3 of these locks are instances of one class, mutex@" in f.message
    assert "#2" in f.message and "#3" in f.message


def test_one_line_cycle_is_not_reported_as_recursion() -> None:
    k = _run(one_line_cycle)
    assert "lock_order" in _kinds(k)
    assert "lock_recursion" not in _kinds(k)


# ---------------------------------------------------------------------- a wrapper class

class Lock:
    """A firmware-style lock class (a C++ ``Lock`` around ``xSemaphoreCreateMutex``)."""

    def __init__(self, lock_class: str | None = None) -> None:
        self.h = xSemaphoreCreateMutex()  # every Lock's mutex is created on this line
        if lock_class is not None:
            lockdep_set_class(self.h, lock_class)

    def lock(self) -> None:
        xSemaphoreTake(self.h, portMAX_DELAY)

    def unlock(self) -> None:
        xSemaphoreGive(self.h)


def _wrapped(cycle: bool) -> None:
    a, b, c = Lock(), Lock(), Lock()
    _three_tasks(a, b, c, cycle, Lock.lock, Lock.unlock)


def wrapper_consistent() -> None:
    _wrapped(cycle=False)


def wrapper_cycle() -> None:
    _wrapped(cycle=True)


def test_wrapper_instances_in_a_consistent_order_are_clean() -> None:
    r = explore(wrapper_consistent, runs=300, until_ms=UNTIL_MS)
    assert not r.failed, r.finding
    assert r.runs == 300


def test_wrapper_instances_in_a_cycle_are_a_lock_order_inversion() -> None:
    k = _run(wrapper_cycle)
    assert _kinds(k) == ["lock_order"], k.findings
    f = k.findings[0]
    assert set(f.tasks) == {"t1", "t2", "t3"}
    assert len(set(f.data["cycle"])) == 3


def test_two_inversions_among_wrapper_instances_are_two_findings() -> None:
    """All edges have the wrapper's take site, yet disjoint cycles are separate bugs."""
    def app_main() -> None:
        a, b, c, d = Lock(), Lock(), Lock(), Lock()
        spawn(_nester([(a, b), (c, d)], Lock.lock, Lock.unlock, 0), "t1", 3, 0)
        spawn(_nester([(b, a), (d, c)], Lock.lock, Lock.unlock, 300), "t2", 2, 1)

    k = _run(app_main)
    assert _kinds(k) == ["lock_order", "lock_order"]
    assert not set(k.findings[0].data["cycle"]) & set(k.findings[1].data["cycle"])


def test_two_wrapper_instances_nested_are_clean() -> None:
    def app_main() -> None:
        outer, inner = Lock(), Lock()
        outer.lock()
        inner.lock()
        inner.unlock()
        outer.unlock()
        _park()

    assert _kinds(_run(app_main)) == []


# ---------------------------------------------------------------------- the same instance

def test_same_mutex_taken_twice_is_still_reported() -> None:
    def app_main() -> None:
        m = xSemaphoreCreateMutex()
        xSemaphoreTake(m, portMAX_DELAY)
        xSemaphoreTake(m, portMAX_DELAY)
        _park()

    k = _run(app_main)
    assert _kinds(k) == ["misuse"]  # the kernel's: FreeRTOS mutexes are not recursive
    assert "already holds" in k.findings[0].message


def test_lockdep_reports_blocking_on_a_held_mutex_as_recursion() -> None:
    """The detector's own check, for a take that blocks on the taker's mutex (the kernel stops
    such a take as misuse first, so the blocked event is handed to the detector directly)."""
    det = Lockdep()

    def app_main() -> None:
        m = xSemaphoreCreateMutex()
        xSemaphoreTake(m, portMAX_DELAY)
        me = current_kernel().actor
        det.task_state(current_kernel().now_ns, me, "blocked", "take", m)
        _park()

    k = Kernel(strategy=None, monitors=[DetectorSet([det], stop="never")], stop_on="never")
    k.run(app_main, until_ms=2)
    assert _kinds(k) == ["lock_recursion"]
    assert "while holding it" in k.findings[0].message


def test_recursive_mutex_and_portmux_taken_twice_are_clean() -> None:
    def app_main() -> None:
        r = xSemaphoreCreateRecursiveMutex()
        other = xSemaphoreCreateMutex()
        mux = portMUX_TYPE("mux")
        xSemaphoreTakeRecursive(r, portMAX_DELAY)
        xSemaphoreTake(other, portMAX_DELAY)
        xSemaphoreTakeRecursive(r, portMAX_DELAY)
        xSemaphoreGiveRecursive(r)
        xSemaphoreGive(other)
        xSemaphoreGiveRecursive(r)
        portENTER_CRITICAL(mux)
        portENTER_CRITICAL(mux)  # ESP-IDF spinlocks are recursive on their core
        portEXIT_CRITICAL(mux)
        portEXIT_CRITICAL(mux)
        _park()

    assert _kinds(_run(app_main)) == []


# ---------------------------------------------------------------------- named classes

def test_nesting_two_locks_of_a_named_class_is_recursion() -> None:
    def app_main() -> None:
        outer, inner = Lock("Lock"), Lock("Lock")
        outer.lock()
        inner.lock()
        inner.unlock()
        outer.unlock()
        _park()

    k = _run(app_main)
    assert _kinds(k) == ["lock_recursion"]
    f = k.findings[0]
    assert f.data["lock_class"] == "Lock" and "of the same class" in f.message


def test_a_named_class_can_join_locks_created_at_different_sites() -> None:
    def app_main() -> None:
        a = lockdep_set_class(xSemaphoreCreateMutex(), "bus")
        b = lockdep_set_class(portMUX_TYPE("b"), "bus")
        xSemaphoreTake(a, portMAX_DELAY)
        portENTER_CRITICAL(b)
        portEXIT_CRITICAL(b)
        xSemaphoreGive(a)
        _park()

    k = _run(app_main)
    assert _kinds(k) == ["lock_recursion"]
    assert k.findings[0].data["lock_class"] == "bus"


def _cross_instances(named: bool) -> None:
    """t1 nests a1 -> b1, t2 nests b2 -> a2: no cycle among instances, one among classes."""
    a1, a2 = (Lock("A" if named else None) for _ in range(2))
    b1, b2 = (Lock("B" if named else None) for _ in range(2))
    spawn(_nester([(a1, b1)], Lock.lock, Lock.unlock, 0), "t1", 3, 0)
    spawn(_nester([(b2, a2)], Lock.lock, Lock.unlock, 300), "t2", 2, 1)


def test_named_classes_find_an_order_inversion_across_instances() -> None:
    k = _run(lambda: _cross_instances(named=True))
    assert _kinds(k) == ["lock_order"]
    f = k.findings[0]
    assert f.data["classes"] == ["A", "B"] or f.data["classes"] == ["B", "A"]
    assert "(class 'A')" in f.message and "(class 'B')" in f.message


def test_unnamed_instances_across_pairs_are_clean() -> None:
    assert _kinds(_run(lambda: _cross_instances(named=False))) == []


def test_lockdep_set_class_rejects_bad_input() -> None:
    errors: list[Exception] = []

    def app_main() -> None:
        m = xSemaphoreCreateMutex()
        for lock, name in ((xSemaphoreCreateBinary(), "x"), (m, ""), (m, 3)):
            try:
                lockdep_set_class(lock, name)
            except (TypeError, ValueError) as e:
                errors.append(e)
        _park()

    _run(app_main, until_ms=1)
    assert [type(e) for e in errors] == [TypeError, ValueError, ValueError]
    assert "binary" in str(errors[0]) and "non-empty string" in str(errors[1])


def test_lockdep_set_class_returns_the_lock() -> None:
    def app_main() -> None:
        m = xSemaphoreCreateMutex()
        assert lockdep_set_class(m, "cls") is m and m.lock_class == "cls"
        _park()

    assert _kinds(_run(app_main, until_ms=1)) == []


@pytest.mark.parametrize("program", [one_line_cycle, wrapper_cycle])
def test_cycle_report_is_deterministic(program: Any) -> None:
    a, b = _run(program), _run(program)
    assert [f.message for f in a.findings] == [f.message for f in b.findings]
