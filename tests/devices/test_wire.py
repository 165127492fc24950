"""Arduino Wire on the kernel: return codes, the repeated-start lock, blocking time, recovery."""

from __future__ import annotations

from devices import faults as F
from devices.i2c_bus import DEFAULT_OVERHEAD_NS
from emu.arduino import (
    HIGH,
    LOW,
    OUTPUT_OPEN_DRAIN,
    Wire,
    delayMicroseconds,
    digitalRead,
    digitalWrite,
    pinMode,
)
from emu.freertos import vTaskDelay, xTaskCreatePinnedToCore
from emu.kernel import current_kernel
from emu.wire import I2C_BUFFER_LENGTH, TwoWire
from tests.devices.helpers import make_bus, run
from tests.devices.test_i2c_bus import Mem

SDA, SCL = 5, 6


def test_return_codes_and_read() -> None:
    dev = Mem()
    bus = make_bus(dev)
    out: dict[str, object] = {}

    def app() -> None:
        Wire.beginTransmission(0x50)
        Wire.write(0x10)
        out["ok"] = Wire.endTransmission()
        out["n"] = Wire.requestFrom(0x50, 3)
        out["bytes"] = [Wire.read() for _ in range(4)]
        Wire.beginTransmission(0x33)
        out["addr_nack"] = Wire.endTransmission()
        dev.nack_from = 1
        Wire.beginTransmission(0x50)
        Wire.write(b"\x00\x01")
        out["data_nack"] = Wire.endTransmission()
        out["idf"] = TwoWire(0, esp_idf_codes=True)
        out["n_bad"] = Wire.requestFrom(0x33, 2)
        out["avail"] = Wire.available()

    run(bus, app, 100)
    assert out["ok"] == 0 and out["n"] == 3
    assert out["bytes"] == [0x10, 0x11, 0x12, -1]
    assert out["addr_nack"] == 2 and out["data_nack"] == 3
    assert out["n_bad"] == 0 and out["avail"] == 0


def test_repeated_start_is_one_transaction_holding_the_lock() -> None:
    bus = make_bus(Mem())
    order: list[str] = []
    times: dict[str, int] = {}

    def other(_: object) -> None:
        vTaskDelay(1)                    # runs while main is between the two calls
        Wire.beginTransmission(0x50)     # must wait for main's requestFrom
        order.append("other-begin")
        Wire.write(0x40)
        Wire.endTransmission()

    def app() -> None:
        k = current_kernel()
        xTaskCreatePinnedToCore(other, "other", 4096, None, 1, None, 0)
        Wire.beginTransmission(0x50)
        Wire.write(0x20)
        assert Wire.endTransmission(False) == 0
        order.append("main-held")
        vTaskDelay(3)                    # the lock stays held across this
        t0 = k.now_ns
        n = Wire.requestFrom(0x50, 2)
        times["read"] = k.now_ns - t0
        order.append(f"main-read-{n}")
        vTaskDelay(2)

    run(bus, app, 100)
    assert order == ["main-held", "main-read-2", "other-begin"]
    rw = [(r.rw, r.data, r.task.name) for r in bus.log]
    assert rw[0] == ("w", b"\x20", "main") and rw[1] == ("r", b"\x20\x21", "main")
    assert rw[2] == ("w", b"\x40", "other")
    # write + Sr + read: 1 + 18 + 1 + 27 + 1 bits, one driver overhead
    assert times["read"] == DEFAULT_OVERHEAD_NS + 48 * 2_500
    assert bus.log[1].t_ns == bus.log[0].t_ns + bus.log[0].dur_ns


def test_caller_blocks_for_bus_time_and_its_core_runs_others() -> None:
    bus = make_bus(Mem())
    seen: dict[str, int] = {}

    def spinner(_: object) -> None:
        k = current_kernel()
        seen["spinner_ran_at"] = k.now_ns
        while True:
            vTaskDelay(100)

    def app() -> None:
        k = current_kernel()
        xTaskCreatePinnedToCore(spinner, "spin", 4096, None, 0 + 1, None, 0)
        t0 = k.now_ns
        Wire.beginTransmission(0x50)
        Wire.write(bytes(30))
        Wire.endTransmission()
        seen["write"] = k.now_ns - t0
        seen["t0"] = t0

    run(bus, app, 50)
    assert seen["write"] == DEFAULT_OVERHEAD_NS + (1 + 9 * 31 + 1) * 2_500
    assert seen["t0"] <= seen["spinner_ran_at"] < seen["t0"] + seen["write"]


def test_buffer_limit_begin_twice_clock_and_timeout() -> None:
    bus = make_bus(Mem())
    out: dict[str, object] = {}

    def app() -> None:
        out["again"] = Wire.begin()
        out["clock"] = Wire.getClock()
        out["tmo"] = Wire.getTimeOut()
        Wire.beginTransmission(0x50)
        out["w1"] = Wire.write(bytes(100))
        out["w2"] = Wire.write(bytes(100))
        out["w3"] = Wire.write(1)
        Wire.endTransmission()
        bus.add_fault(F.timeout(0x50))
        k = current_kernel()
        t0 = k.now_ns
        Wire.beginTransmission(0x50)
        out["timeout"] = Wire.endTransmission()
        out["t"] = k.now_ns - t0
        Wire.setClock(100_000)
        t0 = k.now_ns
        Wire.beginTransmission(0x50)
        Wire.endTransmission()
        out["t100k"] = k.now_ns - t0

    run(bus, app, 500)
    assert out["again"] is True and out["clock"] == 400_000 and out["tmo"] == 100
    assert (out["w1"], out["w2"], out["w3"]) == (100, I2C_BUFFER_LENGTH - 100, 0)
    assert out["timeout"] == 5 and out["t"] == 100_000_000
    assert out["t100k"] == DEFAULT_OVERHEAD_NS + 11 * 10_000


def bus_recovery() -> int:
    """The firmware's start-up recovery (firmware-tasks.md section 4 step 4): clock SCL while
    SDA is low, up to 9 times at 5 us half periods, then a STOP; returns the clocks given."""
    pinMode(SDA, OUTPUT_OPEN_DRAIN)
    pinMode(SCL, OUTPUT_OPEN_DRAIN)
    digitalWrite(SDA, HIGH)
    digitalWrite(SCL, HIGH)
    delayMicroseconds(5)
    n = 0
    while digitalRead(SDA) == LOW and n < 9:
        digitalWrite(SCL, LOW)
        delayMicroseconds(5)
        digitalWrite(SCL, HIGH)
        delayMicroseconds(5)
        n += 1
    digitalWrite(SDA, LOW)
    delayMicroseconds(5)
    digitalWrite(SCL, HIGH)
    delayMicroseconds(5)
    digitalWrite(SDA, HIGH)
    return n


def test_stuck_sda_cleared_by_bit_banged_recovery() -> None:
    bus = make_bus(Mem())
    bus.add_fault(F.sda_stuck(0x50, at_ns=0, clocks=7))
    out: dict[str, object] = {}

    def app() -> None:
        Wire.beginTransmission(0x50)
        out["stuck"] = Wire.endTransmission()
        Wire.end()
        out["sda_before"] = (pinMode(SDA, OUTPUT_OPEN_DRAIN), digitalRead(SDA))[1]
        out["clocks"] = bus_recovery()
        out["sda_after"] = digitalRead(SDA)
        Wire.begin(SDA, SCL)
        Wire.setClock(400_000)
        Wire.beginTransmission(0x50)
        out["after"] = Wire.endTransmission()

    run(bus, app, 100)
    assert out["stuck"] == 5 and out["sda_before"] == 0
    assert out["clocks"] == 7 and out["sda_after"] == 1
    assert out["after"] == 0 and not bus.stuck


def test_stuck_sda_needing_more_than_nine_clocks_stays_stuck() -> None:
    bus = make_bus(Mem())
    bus.add_fault(F.sda_stuck(0x50, at_ns=0, clocks=12))
    out: dict[str, object] = {}

    def app() -> None:
        Wire.end()
        out["clocks"] = bus_recovery()
        Wire.begin(SDA, SCL)
        Wire.beginTransmission(0x50)
        out["after"] = Wire.endTransmission()

    run(bus, app, 100)
    assert out["clocks"] == 9 and out["after"] == 5 and bus.stuck


def test_bypassed_hal_lock_gives_bus_conflict_finding() -> None:
    bus = make_bus(Mem())
    raw = TwoWire(0, hal_locks=False)

    def writer(_: object) -> None:
        for _ in range(5):
            raw.beginTransmission(0x50)
            raw.write(bytes(20))
            raw.endTransmission()
        while True:
            vTaskDelay(100)

    def app() -> None:
        xTaskCreatePinnedToCore(writer, "w0", 4096, None, 2, None, 0)
        xTaskCreatePinnedToCore(writer, "w1", 4096, None, 2, None, 1)
        vTaskDelay(20)

    k = run(bus, app, 50, stop_on="never")
    assert any(f.kind == "bus_conflict" for f in k.findings)


def test_esp_restart_gives_a_fresh_wire_and_devices_keep_state() -> None:
    from devices.pca9685 import PCA9685
    from emu.freertos import esp_restart

    pca = PCA9685()
    bus = make_bus(pca)
    seen: list[tuple[int, bool, int, int]] = []
    first: list[object] = []

    def app() -> None:
        k = current_kernel()
        if k.boot_count == 0:
            first.append(k.locals["wire0"])
            Wire.setClock(123_000)
            Wire.beginTransmission(0x40)
            Wire.write(b"\x00\x20")
            Wire.endTransmission()
            esp_restart()
        st = k.locals.get("wire0")
        seen.append((k.boot_count, st is not first[0], Wire.getClock(), pca.mode1))

    k = run(bus, app, 50)
    assert k.boot_count == 1
    # a new Wire state per boot (the run helper begins it at 400 kHz); the chip kept MODE1
    assert seen == [(1, True, 400_000, 0x20)]
