"""std::atomic: a release/acquire publication is race-free, a relaxed one is a race; release
sequences end at a plain store; atomic operations are scheduling points and never races."""

from __future__ import annotations

import pytest

from emu.atomic import Atomic
from emu.explore import explore
from emu.freertos import cpu_us, vTaskDelay, vTaskDelete, xTaskCreatePinnedToCore
from emu.kernel import current_kernel
from emu.shared import Shared
from services.util.atomic_flags import AtomicBits, AtomicFlag


def _publication(store_order: str, load_order: str, via_rmw: str | None = None):
    def app_main() -> None:
        data = Shared("payload", 0)
        ready = Atomic("ready", 0)
        current_kernel().hw["seen"] = seen = []

        def producer(_: object) -> None:
            data.set(42)
            cpu_us(5)
            ready.store(1, store_order)
            vTaskDelete(None)

        def relay(_: object) -> None:
            while ready.load("relaxed") == 0:
                vTaskDelay(1)
            if via_rmw == "rmw":
                ready.fetch_add(1, "relaxed")
            elif via_rmw == "store":
                ready.store(2, "relaxed")
            vTaskDelete(None)

        def consumer(_: object) -> None:
            if via_rmw is None:
                while ready.load(load_order) < 1:
                    vTaskDelay(1)
            else:  # its only acquiring load reads the relay's value
                while ready.load("relaxed") < 2:
                    vTaskDelay(1)
                ready.load(load_order)
            seen.append(data.get())
            vTaskDelete(None)

        xTaskCreatePinnedToCore(producer, "producer", 2048, None, 3, None, 0)
        xTaskCreatePinnedToCore(consumer, "consumer", 2048, None, 3, None, 1)
        if via_rmw is not None:
            xTaskCreatePinnedToCore(relay, "relay", 2048, None, 2, None, 1)
        vTaskDelete(None)
    return app_main


def _got_it(k: object) -> bool:
    return k.hw["seen"] == [42]  # type: ignore[attr-defined]


@pytest.mark.parametrize(("store", "load"), [("release", "acquire"), ("seq_cst", "seq_cst"),
                                             ("release", "consume")])
def test_release_acquire_publication_is_clean_over_300_schedules(store: str, load: str) -> None:
    res = explore(_publication(store, load), runs=300, until_ms=10, check=_got_it,
                  fail_on="warning")
    assert not res.failed, str(res.finding)


@pytest.mark.parametrize(("store", "load"), [("relaxed", "acquire"), ("release", "relaxed")])
def test_publication_without_both_halves_is_a_race(store: str, load: str) -> None:
    res = explore(_publication(store, load), runs=1, until_ms=10, check=_got_it)
    assert res.failed and res.finding.kind == "race", str(res.finding)
    assert "payload" in res.finding.message


def test_a_relaxed_rmw_continues_the_release_sequence() -> None:
    res = explore(_publication("release", "acquire", via_rmw="rmw"), runs=100, until_ms=20,
                  check=_got_it, fail_on="warning")
    assert not res.failed, str(res.finding)


def test_a_plain_store_by_another_task_ends_the_release_sequence() -> None:
    res = explore(_publication("release", "acquire", via_rmw="store"), runs=1, until_ms=20,
                  check=_got_it)
    assert res.failed and res.finding.kind == "race", str(res.finding)


def test_atomic_counter_loses_no_increment_and_is_no_race() -> None:
    def app_main() -> None:
        n = Atomic("count", 0, bits=32)
        current_kernel().hw["n"] = n

        def worker(_: object) -> None:
            for _i in range(20):
                n.fetch_add(1, "relaxed")
                cpu_us(3)
            vTaskDelete(None)

        xTaskCreatePinnedToCore(worker, "w0", 2048, None, 3, None, 0)
        xTaskCreatePinnedToCore(worker, "w1", 2048, None, 3, None, 1)
        vTaskDelete(None)

    res = explore(app_main, runs=200, until_ms=5, fail_on="warning",
                  check=lambda k: k.hw["n"].peek() == 40)
    assert not res.failed, str(res.finding)


def test_compare_exchange_and_wrapping() -> None:
    a = Atomic("a", 5, bits=8)
    assert a.compare_exchange_strong(5, 7) == (True, 5) and a.peek() == 7
    assert a.compare_exchange_strong(5, 9) == (False, 7) and a.peek() == 7
    assert a.fetch_sub(8) == 7 and a.peek() == 255
    with pytest.raises(ValueError, match="memory order 'acquire'"):
        a.store(1, "acquire")
    with pytest.raises(ValueError, match="memory order 'release'"):
        a.load("release")


def test_atomic_flag_wrappers_are_atomic_operations() -> None:
    f, b = AtomicFlag(), AtomicBits(0xFFFF_FFFF)
    assert not f.test() and not f.exchange(True) and f.test_and_clear() and not f
    assert b.clear(0x1) == 0xFFFF_FFFF and not b.test(0x1) and b.test_all(0x6)
    assert b.set(0x1_0000_0001) == 0xFFFF_FFFE and b.load() == 0xFFFF_FFFF
