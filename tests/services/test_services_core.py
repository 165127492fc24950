"""Core pieces of the firmware port: fixes, costs, PoseBus, bus locks, TaskUtil, AtomicFlags,
BoardPowerLib and setup's I2C start with its bus-recovery clocking."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import pytest

from devices import faults as F
from devices.bmi270 import BMI270
from devices.i2c_bus import I2CBus
from emu import Kernel
from emu.arduino import Wire, delay
from emu.freertos import esp_restart, vTaskDelay, vTaskDelete, xTaskCreatePinnedToCore
from emu.hooks import Monitor
from services import costs
from services.board_power_lib import BoardPowerLib
from services.core import bus_locks
from services.core.bus_locks import (
    I2C_LOCK,
    I2C_UNLOCK,
    I2CBusLock,
    LockingWire,
    create_i2c_mutex,
    i2c_mutex,
)
from services.core.odometry_lib import Pose2D
from services.core.pose_bus import PoseBus
from services.fixes import FIXES, FirmwareFixes
from services.main import Firmware, make_fs
from services.util.atomic_flags import AtomicBits, AtomicFlag, Flags
from services.util.task_util import STACK_KB, CreateTaskPinned, CreateTaskPSRAM, Periodic


def run(app: Callable[[], None], until_ms: float = 100, **kw: Any) -> Kernel:
    k = Kernel(seed=0, **kw)
    k.run(app, until_ms=until_ms)
    return k


class Recorder(Monitor):
    """Shared-state accesses and critical sections."""

    def __init__(self) -> None:
        self.accesses: list[tuple[str, str, bool]] = []
        self.crits: list[tuple[str, bool]] = []

    def access(self, t_ns: int, actor: Any, cell: Any, write: bool, site: str) -> None:
        self.accesses.append((cell.name, actor.name if actor else "-", write))

    def crit(self, t_ns: int, core: int, mux: Any, enter: bool, spin_ns: int) -> None:
        self.crits.append((str(mux), enter))


# ---------------------------------------------------------------------- fixes and costs


def test_fixes_default_to_faithful_and_document_themselves() -> None:
    f = FirmwareFixes()
    assert f.faithful and f.enabled() == ()
    assert set(FirmwareFixes.names()) >= {"h2", "h3", "h4", "h5", "h12", "h13"}
    assert set(FIXES) == set(FirmwareFixes.names())
    for fld in dataclasses.fields(FirmwareFixes):
        assert fld.default is False and fld.metadata["doc"].startswith(FIXES[fld.name].hazard)
        info = FIXES[fld.name]
        assert info.problem and info.change and info.where
    assert FirmwareFixes.of(["h2", "h13"]).enabled() == ("h2", "h13")
    assert FirmwareFixes.all().enabled() == FirmwareFixes.names()
    with pytest.raises(ValueError):
        FirmwareFixes.of(["h99"])
    with pytest.raises(dataclasses.FrozenInstanceError):
        f.h2 = True  # type: ignore[misc]


def test_cost_table_is_data_with_sources() -> None:
    assert "odom.integrate" in costs.COSTS and "motion.control" in costs.COSTS
    assert "lidar.publish" in costs.COSTS
    for c in costs.COSTS.values():
        assert c.us > 0 and c.jitter_us >= 0 and c.what and c.source



def test_cost_is_virtual_cpu_time() -> None:
    seen: list[int] = []

    def app() -> None:
        from emu.kernel import current_kernel
        k = current_kernel()
        a = k.now_ns
        costs.cost("setup.config_load")
        seen.append(k.now_ns - a)
    run(app)
    assert seen[0] == pytest.approx(costs.COSTS["setup.config_load"].us * 1000, rel=0.01)


# ---------------------------------------------------------------------- PoseBus


def test_pose_bus_copies_in_critical_sections_and_is_instrumented() -> None:
    rec = Recorder()
    out: list[Pose2D] = []

    def app() -> None:
        bus = PoseBus()
        bus.update(Pose2D(1.0, 2.0, 0.5))
        out.append(bus.get())
        bus.update_yaw(1.5)
        out.append(bus.get())
        bus.reset()
        out.append(bus.get())
    run(app, monitors=[rec])
    assert out == [Pose2D(1.0, 2.0, 0.5), Pose2D(1.0, 2.0, 1.5), Pose2D(0.0, 0.0, 0.0)]
    names = {a[0] for a in rec.accesses}
    assert {"PoseBus.pose.x_mm", "PoseBus.pose.y_mm", "PoseBus.pose.yaw_rad"} <= names
    assert sum(1 for _, enter in rec.crits if enter) == 6
    assert all("PoseBus.mux_" in m for m, _ in rec.crits)


def test_pose_bus_stores_c_floats() -> None:
    res: list[float] = []

    def app() -> None:
        bus = PoseBus()
        bus.update(Pose2D(0.1, 0.0, 0.0))
        res.append(bus.get().x_mm)
    run(app)
    assert res[0] != 0.1 and res[0] == pytest.approx(0.1, rel=1e-7)


# ---------------------------------------------------------------------- bus locks


def test_null_handle_means_no_locking() -> None:
    res: dict[str, Any] = {}

    def app() -> None:
        res["before"] = i2c_mutex()
        res["lock"] = I2C_LOCK(10)
        I2C_UNLOCK()
        res["driver"] = I2CBusLock().lock(10)
    run(app)
    assert res == {"before": None, "lock": True, "driver": True}
    assert bus_locks.g_i2cMutex is None  # outside a run: no boot, a null handle


def test_g_i2c_mutex_created_named_and_per_boot() -> None:
    res: list[Any] = []

    def app() -> None:
        from emu.kernel import current_kernel
        k = current_kernel()
        res.append(bus_locks.g_i2cMutex)
        if k.boot_count == 0:
            m1 = create_i2c_mutex()
            m2 = create_i2c_mutex()  # startI2C_ deletes the old mutex first
            res.extend([m1.name, m1.deleted, m2 is bus_locks.g_i2cMutex])
            esp_restart()
        vTaskDelay(10)
    k = run(app, 50)
    assert res == [None, "g_i2cMutex", True, True, None]
    assert k.boot_count == 1


def test_i2c_lock_times_out_and_driver_lock_reads_the_global() -> None:
    res: dict[str, Any] = {}

    def app() -> None:
        drv = I2CBusLock()
        create_i2c_mutex()

        def holder(_: Any) -> None:
            I2C_LOCK()
            delay(30)
            I2C_UNLOCK()
            vTaskDelete(None)
        xTaskCreatePinnedToCore(holder, "holder", 2048, None, 3, None, 1)
        vTaskDelay(1)
        res["short"] = drv.lock(10)
        res["long"] = drv.lock(50)
        drv.unlock()
    run(app)
    assert res == {"short": False, "long": True}


def test_locking_wire_holds_the_mutex_per_transaction() -> None:
    res: dict[str, Any] = {}
    bus = I2CBus("i2c0", freq_hz=400_000)
    bus.attach_device(BMI270(None))

    def app() -> None:
        Wire.begin(5, 6)
        Wire.setClock(400_000)
        m = create_i2c_mutex()
        lw = LockingWire(Wire, 20)
        delay(5)  # the BMI270 answers a few ms after its power-on reset
        lw.beginTransmission(0x68)
        lw.write(0x00)
        res["held_during_write"] = m.holder is not None
        res["end"] = lw.endTransmission(False)
        res["held_across_sr"] = m.holder is not None
        res["n"] = lw.requestFrom(0x68, 1)
        res["chip_id"] = lw.read()
        res["free_after"] = m.holder is None

        def holder(_: Any) -> None:
            I2C_LOCK()
            delay(60)
            I2C_UNLOCK()
            vTaskDelete(None)
        xTaskCreatePinnedToCore(holder, "holder", 2048, None, 3, None, 1)
        vTaskDelay(1)
        lw.beginTransmission(0x68)
        lw.write(0x00)
        res["timeout_code"] = lw.endTransmission()
        res["lone_read"] = lw.requestFrom(0x68, 1)
        res["timeouts"] = lw.lock_timeouts

    k = Kernel(seed=0)
    bus.attach(k)
    k.hw["i2c0"] = bus
    k.run(app, until_ms=100)
    assert res == {"held_during_write": True, "end": 0, "held_across_sr": True, "n": 1,
                   "chip_id": 0x24, "free_after": True, "timeout_code": 5, "lone_read": 0,
                   "timeouts": 2}


# ---------------------------------------------------------------------- TaskUtil, AtomicFlags


def test_task_util_creates_tasks_as_the_firmware() -> None:
    ticks: list[int] = []

    def app() -> None:
        from emu.freertos import xTaskGetTickCount
        CreateTaskPSRAM(lambda _: Periodic(10, lambda: ticks.append(xTaskGetTickCount())),
                        "psram", STACK_KB(6), None, 3, 1)
        CreateTaskPinned(lambda _: vTaskDelay(1000), "pinned", STACK_KB(2), None, 2, 0)
    k = run(app, 55)
    by = {t.name: t for t in k.tasks}
    assert (by["psram"].caps, by["psram"].extra.get("with_caps"), by["psram"].stack_bytes) == \
        ("psram", True, 6144)
    assert (by["pinned"].caps, by["pinned"].affinity, by["pinned"].base_prio) == \
        ("internal", 0, 2)
    assert ticks == [0, 10, 20, 30, 40, 50]


def test_atomic_flags() -> None:
    f = AtomicFlag()
    assert not f.test()
    f.set()
    assert f.exchange(False) is True and not f
    b = AtomicBits()
    assert b.set(Flags.IDLE | Flags.READY) == 0
    assert b.test(Flags.IDLE) and b.test_all(Flags.IDLE | Flags.READY)
    assert b.clear(Flags.IDLE) == int(Flags.IDLE | Flags.READY)
    assert b.load() == int(Flags.READY)


# ---------------------------------------------------------------------- BoardPowerLib


def test_board_power_pins_and_battery() -> None:
    res: dict[str, Any] = {}

    def app() -> None:
        from emu.kernel import current_kernel
        pins = current_kernel().pins
        pins.set_analog(3, lambda: 2200)
        pins.set_driver(1, lambda: 1)
        p = BoardPowerLib()
        p.begin()
        res["rail"] = (p.system_enabled(), pins.read(43))
        p.set_system_enabled(False)
        res["off"] = (p.system_enabled(), pins.read(43))
        res["usb"] = p.usb_present()
        res["v"] = p.battery_volts()
    run(app)
    assert res["rail"] == (True, 1) and res["off"] == (False, 0) and res["usb"]
    assert res["v"] == pytest.approx(2200 / 4095 * 3.3 * 2 + 0.18)


# ---------------------------------------------------------------------- setup's I2C start


def test_i2c_start_recovers_a_stuck_bus() -> None:
    bus = I2CBus("i2c0", freq_hz=100_000)
    bus.attach_device(BMI270(None))
    bus.add_fault(F.sda_stuck(clocks=5, at_ns=0))
    fw = Firmware(FirmwareFixes(), make_fs(None))

    def app() -> None:
        fw.start_i2c()

    k = Kernel(seed=0)
    bus.attach(k)
    k.hw["i2c0"] = bus
    k.run(app, until_ms=20)
    assert fw.recovery_clocks == 5 and not bus.stuck
    scl = k.pins.history[6]
    rises = [t for t, level in scl if level == 1]
    assert [b - a for a, b in zip(rises, rises[1:], strict=False)][:4] == [10_000] * 4
    assert k.log == ["[BugBot] I2C mutex recreated"]  # the recovery itself prints nothing
    assert k.now_ns >= 2_000_000  # end / 2 ms / begin
