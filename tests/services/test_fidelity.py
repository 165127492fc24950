"""Firmware behaviour the port once changed (issue 14): each test pins what the firmware does."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pytest

from emu import Kernel
from emu.arduino import millis
from emu.freertos import vTaskDelay
from emu.kernel import current_kernel
from services.config.app_config import ARENA, AppConfig
from services.config.config_service import ConfigService, format_section
from services.config.littlefs import LittleFS
from services.drivers.bmi270_driver import BMI270Driver
from services.drivers.lidar_lib import LidarLib
from services.drivers.sparkfun_bmi270 import BMI270_SensorData
from services.fixes import FirmwareFixes
from tests.services.test_services_motion import Rig, run_rig

# ---------------------------------------------------------------------- MotionService


def _who_stores(fixes: FirmwareFixes, last: tuple[float, float, float] = (0.0, 0.0, 0.0)
                ) -> list[str]:
    """Tasks that stored the shared command during a run where the host sends ``last`` (by
    default a stop), then is silent."""
    stores: list[str] = []

    def script(r: Rig) -> None:
        m = r.motion
        orig = m._store_cmd
        orig_clear = m._deadman_clear

        def spy(L: float, T: float, R: float, rx_ms: int | None = None) -> None:
            stores.append(current_kernel().current_task.name)
            orig(L, T, R, rx_ms)

        def spy_clear(now: int, teleop: int) -> bool:
            cleared = orig_clear(now, teleop)
            if cleared:  # checked and zeroed in one cmdMux_ section
                stores.append(current_kernel().current_task.name)
            return cleared
        m._store_cmd = spy  # type: ignore[method-assign]
        m._deadman_clear = spy_clear  # type: ignore[method-assign]
        vTaskDelay(100)
        m.set_command_vec(*last)  # then silence: teleop_timeout_ms (500) passes
    run_rig(fixes, 1500, script)
    return stores


def test_teleop_timeout_zeroes_local_copies_only() -> None:
    # MotionService.cpp:155-161: the timeout path zeroes the task's local L, T, R; the motion
    # task never writes the shared command (which could overwrite a command arriving then)
    assert _who_stores(FirmwareFixes()) == ["script"]


def test_h4_deadman_still_stores_zero_into_the_command() -> None:
    stores = _who_stores(FirmwareFixes(h4=True), (0.5, 0.0, 0.0))
    assert stores == ["script", "motion"]  # the fix's deadman zeroes the stored command


def test_sleep_request_does_not_notify_the_motion_task() -> None:
    def script(r: Rig) -> None:
        vTaskDelay(105 - millis())  # between two 20 ms timeouts of the motion wait
        r.log["req_ns"] = r.k.now_ns
        r.motion.request_sleep()
    r = run_rig(FirmwareFixes(), 200, script)
    req = r.log["req_ns"]
    after = [t for t in r.motion.stats.wake_ns if t >= req]
    assert after and after[0] > req  # parked on its next timeout, not woken by the request
    assert r.motion.is_idle()


# ---------------------------------------------------------------------- BMI270Driver


class FakeImu:
    """The SparkFun object: hands out one fixed sample and counts reads."""

    def __init__(self, gx: float = 0.0, gy: float = 0.0, gz: float = 0.0) -> None:
        self.data = BMI270_SensorData(gyroX=gx, gyroY=gy, gyroZ=gz)
        self.reads = 0

    def get_sensor_data(self) -> int:
        self.reads += 1
        return 0


class CountingWire:
    """A Wire that only counts transmissions."""

    def __init__(self) -> None:
        self.tx = 0

    def beginTransmission(self, addr: int) -> None:
        self.tx += 1

    def write(self, b: int) -> int:
        return 1

    def endTransmission(self, stop: bool = True) -> int:
        return 0


@pytest.mark.parametrize("axis", ["gx", "gy", "gz"])
@pytest.mark.parametrize("bad", [math.nan, math.inf, 2000.5, -3000.0])
def test_bmi270_range_guard_checks_all_three_gyro_axes(axis: str, bad: float) -> None:
    drv = BMI270Driver(lock=None)
    drv.imu = FakeImu(**{axis: bad})  # type: ignore[assignment]
    assert drv.read_sensor() is False
    drv.imu = FakeImu(gx=1999.0, gy=-2000.0, gz=3.0)  # type: ignore[assignment]
    assert drv.read_sensor() is True


def test_bmi270_recalibrate_and_sleep_check_started() -> None:
    wire = CountingWire()
    drv = BMI270Driver(lock=None, wire=wire)
    imu = FakeImu()
    drv.imu = imu  # type: ignore[assignment]
    assert drv.recalibrate_bias() is False and imu.reads == 0  # not started: nothing read
    assert drv.sleep() is True and wire.tx == 0  # not started: nothing written, "ok"


# ---------------------------------------------------------------------- LidarLib


class NackWire:
    """No device answers; records when each probe ended."""

    def __init__(self) -> None:
        self.probes: list[int] = []

    def beginTransmission(self, addr: int) -> None:
        pass

    def endTransmission(self, stop: bool = True) -> int:
        self.probes.append(millis())
        return 2


def test_lidar_probe_waits_10_ms_after_every_failed_probe_even_the_fifth() -> None:
    wire = NackWire()
    done: list[Any] = []

    def app_main() -> None:
        t0 = millis()
        ok = LidarLib().begin(wire)
        done.append((ok, millis() - t0))
        vTaskDelay(1000)
    Kernel(seed=0).run(app_main, until_ms=200)
    assert done == [(False, 50)]  # 5 x (probe + 10 ms), then "probe 0x29 failed"
    assert [b - a for a, b in zip(wire.probes, wire.probes[1:], strict=False)] == [10] * 4


# ---------------------------------------------------------------------- ConfigService


def test_arena_cfg_default_header_is_the_firmwares(tmp_path: Path) -> None:
    (tmp_path / "config").mkdir()
    svc = ConfigService(LittleFS(tmp_path), log=lambda _s: None)
    svc.boot_load()
    data = (tmp_path / "config" / "arena.cfg").read_bytes()
    assert data.split(b"\n")[0] == b"# Arena dimensions and tag layout"
    assert data == format_section(ARENA, AppConfig().arena)  # saveAll writes the same title


def test_config_parse_prints_the_firmwares_lines() -> None:
    from services.config.app_config import WIFI, WifiRuntimeConfig
    from services.config.config_service import parse_config_bytes
    rep = parse_config_bytes(b"\xef\xbb\xbf# title\nhostname=x\nnonsense\nbogus=1\n", WIFI,
                             WifiRuntimeConfig())
    assert rep.serial == ["[CONFIG] Loading /config/wifi.cfg",
                          "[CONFIG] Skipping malformed line in /config/wifi.cfg: \ufeff# title",
                          "[CONFIG] Skipping malformed line in /config/wifi.cfg: nonsense",
                          "[CONFIG][wifi] Unknown key: bogus"]
    rep = parse_config_bytes(b"\xff\xfeh\x00", WIFI, WifiRuntimeConfig())
    assert rep.serial == ["[CONFIG] ERROR: /config/wifi.cfg looks like UTF-16. Save as "
                          "UTF-8/plain text."]


# ---------------------------------------------------------------------- printf


@pytest.mark.parametrize("fmt,args,out", [
    ("%d|%u|%lu", (-1, -1, 2**32 + 7), "-1|4294967295|7"),
    ("%02X %x %#x", (0x9, 255, 255), "09 ff 0xff"),
    ("%.2f %.5f %.1f", (3.14159, -0.000004, 2.25), "3.14 -0.00000 2.2"),
    ("%5d|%-5s|%05.1f", (42, "ab", 3.14159), "   42|ab   |003.1"),
    ("%d %s %c %%", (True, "x", 65), "1 x A %"),
    ("%.2f %f", (float("nan"), float("-inf")), "nan -inf"),
    ("%d", (2**31,), "-2147483648"),
])
def test_c_printf_semantics(fmt: str, args: tuple, out: str) -> None:
    from services.util.c_printf import c_format
    assert c_format(fmt, *args) == out


def test_c_printf_rejects_what_it_does_not_know() -> None:
    from services.util.c_printf import c_format
    with pytest.raises(ValueError, match="missing argument"):
        c_format("%d %d", 1)
    with pytest.raises(ValueError, match="unsupported conversion"):
        c_format("%q", 1)


# ---------------------------------------------------------------------- names in reports


def test_robot_rtos_objects_are_named_as_the_firmware_names_them() -> None:
    import dataclasses

    from emu.hooks import Monitor
    from robot.assembly import build_robot
    from world.scenario import default_scenario

    class Names(Monitor):
        def __init__(self) -> None:
            self.names: set[str] = set()

        def api(self, t_ns: int, actor: Any, op: str, obj: Any, ok: bool, value: Any) -> None:
            n = getattr(obj, "name", None)
            if n is not None and getattr(obj, "kind", None) is not None:
                self.names.add(n)
    m = Names()
    robot = build_robot(dataclasses.replace(default_scenario(), timeline=()), monitors=[m])
    try:
        robot.run(until_ms=2500)
    finally:
        robot.close()
    assert {"g_i2cMutex", "Wire.lock (HAL)", "DroidChime.queue_", "WebWS.sendMtx_",
            "AsyncTCP _async_queue"} <= m.names
    assert not [n for n in m.names if "@" in n], m.names  # no creation-site names


# ---------------------------------------------------------------------- sleep switch lines


def _robot_with_switch(low_from_ms: float | None, until_ms: float) -> list[str]:
    import dataclasses

    from robot.assembly import build_robot
    from services.config.robot_config import ROBOT_CONFIG
    from world.scenario import default_scenario
    robot = build_robot(dataclasses.replace(default_scenario(), timeline=()))
    pin = ROBOT_CONFIG.pins.sleep_toggle
    try:
        if low_from_ms == 0:
            robot.kernel.pins.set_driver(pin, lambda: 0)
            robot.run(until_ms=until_ms)
        else:
            assert low_from_ms is not None
            robot.run(until_ms=low_from_ms)
            robot.kernel.pins.set_driver(pin, lambda: 0)
            robot.run(until_ms=until_ms)
        return list(robot.kernel.log)
    finally:
        robot.close()


def test_switch_at_sleep_on_power_up_prints_the_deep_sleep_lines() -> None:
    log = _robot_with_switch(0, 1500)
    assert log[:3] == ["", "[BugBot] setup()", "[BugBot] wake cause=0, sleepSwitch=0 (SLEEP)"]
    assert log[-2:] == ["[BugBot] Switch is in SLEEP position at boot",
                        "[BugBot] Entering deep sleep immediately"]
    assert "[I2C scan] devices at: 0x29 0x40 0x68 0x70" not in log


def test_switch_moved_to_sleep_cycles_through_the_minimal_sleep_boot() -> None:
    log = _robot_with_switch(3000, 3600)
    at = log.index("[BugBot] Sleep switch moved to SLEEP")
    cycle = ["[BugBot] Sleep switch moved to SLEEP", "[BugBot] scheduling minimal sleep boot"]
    assert log[at:at + 2] == cycle
    rest = [x for x in log[at + 2:] if not x.startswith(("ets ", "rst:"))]  # the ROM's lines
    assert rest[:7] == ["", "[BugBot] minimal-sleep boot", "[BugBot] minimal sleep-entry boot",
                        "[BugBot] sleep toggle not stable LOW on minimal boot, aborting",
                        "[BugBot] usb init: 0"] + cycle  # H20: the endless cycle


def test_usb_plug_prints_a_transition_line() -> None:
    import dataclasses

    from robot.assembly import build_robot
    from services.config.robot_config import ROBOT_CONFIG
    from world.scenario import default_scenario
    robot = build_robot(dataclasses.replace(default_scenario(), timeline=()))
    try:
        robot.run(until_ms=2500)
        robot.kernel.pins.set_driver(ROBOT_CONFIG.pins.usb_detect, lambda: 1)
        robot.run(until_ms=2600)
        log = list(robot.kernel.log)
    finally:
        robot.close()
    assert log.count("[BugBot] usb init: 0") == 1
    assert log[-1] == "[BugBot] usb transition: 0 -> 1"
