"""OdomService and LidarService on small rigs (kernel, I2C bus, BMI270, VL53L5CX): H2, H12, H13."""

from __future__ import annotations

import math
import statistics
from collections.abc import Callable
from typing import Any

import pytest

from devices.bmi270 import BMI270
from devices.i2c_bus import I2CBus
from devices.vl53l5cx import VL53L5CX
from emu import Kernel
from emu.arduino import Wire, delay, delayMicroseconds, millis
from emu.detectors import default_detectors
from emu.freertos import (
    portENTER_CRITICAL,
    portEXIT_CRITICAL,
    vTaskDelay,
    vTaskDelete,
    xTaskCreatePinnedToCore,
)
from services.core.bus_locks import I2C_LOCK, I2C_UNLOCK, create_i2c_mutex
from services.core.pose_bus import PoseBus
from services.fixes import FirmwareFixes
from services.lidar_service import LidarService
from services.odom_service import OdomService
from tests.services.mutex_holds import MutexHolds


class TurnWorld:
    """A world that stands still until ``start_ns``, then turns at ``rate_dps`` (CCW)."""

    def __init__(self, rate_dps: float = 0.0, start_ns: int = 0) -> None:
        self.rate_dps = rate_dps
        self.start_ns = start_ns
        self.t = 0

    def advance_to(self, t_ns: int) -> None:
        self.t = max(self.t, t_ns)

    def imu_truth(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        r = math.radians(self.rate_dps) if self.t >= self.start_ns else 0.0
        return (0.0, 0.0, r), (0.0, 0.0, 9.80665)

    def yaw_deg(self, t_ns: int) -> float:
        return self.rate_dps * max(0, t_ns - self.start_ns) / 1e9


class WallWorld:
    """ToF truth: fixed ranges, zone i at 300 + 10 i mm, all valid."""

    dist = [300.0 + 10 * i for i in range(64)]

    def advance_to(self, t_ns: int) -> None:
        pass

    def tof_truth(self) -> tuple[list[float], list[bool]]:
        return self.dist, [True] * 64


def boot(devices: list[Any], start: Callable[[PoseBus], Any], until_ms: float, *,
         extra: Callable[[Any], None] | None = None, monitors: tuple = ()) -> tuple[Kernel, Any]:
    """Kernel + bus + devices; app_main starts Wire and g_i2cMutex, then the service."""
    k = Kernel(seed=0, monitors=monitors)
    bus = I2CBus("i2c0", freq_hz=400_000)
    for d in devices:
        bus.attach_device(d)
    bus.attach(k)
    k.hw["i2c0"] = bus
    box: list[Any] = [None]

    def app_main() -> None:
        Wire.begin(5, 6)
        Wire.setClock(400_000)
        Wire.setTimeOut(100)
        create_i2c_mutex()
        box[0] = start(PoseBus())
        if extra is not None:
            extra(box[0])
    k.run(app_main, until_ms=until_ms)
    return k, box[0]


def task(fn: Callable[[], None], name: str, core: int, prio: int) -> None:
    def body(_: Any) -> None:
        fn()
        vTaskDelete(None)
    xTaskCreatePinnedToCore(body, name, 4096, None, prio, None, core)


def start_odom(fixes: FirmwareFixes) -> Callable[[PoseBus], OdomService]:
    def start(bus: PoseBus) -> OdomService:
        o = OdomService(fixes)
        o.start(bus, 200)
        return o
    return start


# ---------------------------------------------------------------------- OdomService


def test_odom_task_timing_and_yaw() -> None:
    world = TurnWorld(20.0, start_ns=3_000_000_000)
    k, odom = boot([BMI270(world)], start_odom(FirmwareFixes()), 5000)
    t = next(t for t in k.tasks if t.name == "odom")
    assert (t.affinity, t.base_prio, t.stack_bytes, t.caps) == (1, 3, 6144, "psram")
    p = odom.stats.publish_ns
    assert 2.0e9 < p[0] < 2.8e9  # 500 ms + BMI270 init + 300 x ~5.2 ms bias calibration
    gaps = odom.stats.gaps_ms()
    assert statistics.median(gaps) == pytest.approx(5.0, abs=0.01)
    assert max(gaps) < 6.0
    assert odom.is_ready() and odom.stats.read_failures == 0
    yaw = math.degrees(odom.bus.peek().yaw_rad)
    assert yaw == pytest.approx(world.yaw_deg(k.now_ns), abs=1.0)  # [0, 360), CCW positive


def _gap_under_turn(fixes: FirmwareFixes, hog: bool) -> float:
    """Yaw error after 1 s of a 90 dps turn, with or without an 80 ms bus hog in it."""
    world = TurnWorld(90.0, start_ns=3_000_000_000)

    def extra(_: OdomService) -> None:
        def hold() -> None:
            vTaskDelay(3500)
            I2C_LOCK(None)   # a long bus user: odom's read times out, the gap is ~83 ms
            delay(80)
            I2C_UNLOCK()
        if hog:
            task(hold, "hog", 0, 2)
    k, odom = boot([BMI270(world)], start_odom(fixes), 4000, extra=extra)
    assert (max(odom.stats.gaps_ms()) > 60) == hog
    return math.degrees(odom.bus.peek().yaw_rad) - world.yaw_deg(k.now_ns)


def test_h2_gap_guard_drops_the_rotation_of_a_gap() -> None:
    """Faithful: a > 50 ms gap between samples is not integrated (BMI270Driver.cpp:111)."""
    base = _gap_under_turn(FirmwareFixes(), hog=False)  # spike gate + IIR lag: ~-2.3 deg
    lost = _gap_under_turn(FirmwareFixes(), hog=True) - base
    assert lost == pytest.approx(-90.0 * 0.083, abs=1.0)


def test_h2_fix_gap_guard_integrates_the_gap() -> None:
    base = _gap_under_turn(FirmwareFixes(h2=True), hog=False)
    assert _gap_under_turn(FirmwareFixes(h2=True), hog=True) == pytest.approx(base, abs=0.5)


def _script_calls_driver(fixes: FirmwareFixes) -> Kernel:
    def extra(odom: OdomService) -> None:
        def script() -> None:
            while not odom.is_ready():
                vTaskDelay(10)
            vTaskDelay(100)
            odom.correct_yaw_rad(0.0)
            odom.recalibrate_bias()
            odom.get_accel_horiz_mag_g()
        task(script, "ScriptTask", 0, 2)
    dets = default_detectors(disable=["lockset", "task_wdt", "deadline"], stop="never")
    k, _ = boot([BMI270(TurnWorld())], start_odom(fixes), 4500, extra=extra, monitors=(dets,))
    return k


def _driver_races(k: Kernel) -> list[str]:
    return [f.message for f in k.findings if f.kind == "race" and "BMI270Driver." in f.message]


def test_h12_driver_state_shared_without_a_lock() -> None:
    """Faithful: recalibrate_bias in another task races the odom integrator and its sample."""
    races = _driver_races(_script_calls_driver(FirmwareFixes()))
    assert any("'BMI270Driver.bias_z'" in m for m in races)
    assert any("'BMI270Driver.gz'" in m for m in races)  # the sample read after the unlock


def test_h12_fix_driver_mutex() -> None:
    races = _driver_races(_script_calls_driver(FirmwareFixes(h12=True)))
    assert not races, races[0]


def _second_pose_writer(fixes: FirmwareFixes) -> tuple[int, float]:
    counts = [0]

    def extra(odom: OdomService) -> None:
        bus = odom.bus

        def writer() -> None:  # a PoseService-like x writer on core 0
            while not odom.is_ready():
                vTaskDelay(10)
            t_end = millis() + 200
            while millis() < t_end:
                portENTER_CRITICAL(bus.mux_)
                bus.pose_.x_mm = bus.pose_.x_mm + 1.0
                portEXIT_CRITICAL(bus.mux_)
                counts[0] += 1
                delayMicroseconds(2)
        task(writer, "pose", 0, 2)
    k, odom = boot([BMI270(TurnWorld())], start_odom(fixes), 3000, extra=extra)
    return counts[0], odom.bus.peek().x_mm


def test_h13_pose_rmw_loses_a_second_writers_update() -> None:
    n, x = _second_pose_writer(FirmwareFixes())
    assert n > 1000 and x < n


def test_h13_fix_one_section_publish() -> None:
    n, x = _second_pose_writer(FirmwareFixes(h13=True))
    assert n > 1000 and x == n


# ---------------------------------------------------------------------- LidarService


def _lidar(fixes: FirmwareFixes, until_ms: float = 4600) -> tuple[Kernel, LidarService, Any]:
    mon = MutexHolds()

    def start(_: PoseBus) -> LidarService:
        s = LidarService(fixes)
        s.start(1, 30)
        return s
    k, lidar = boot([VL53L5CX(WallWorld())], start, until_ms, monitors=(mon,))
    return k, lidar, mon


def test_lidar_bring_up_frames_and_snapshot() -> None:
    k, lidar, mon = _lidar(FirmwareFixes())
    t = next(t for t in k.tasks if t.name == "lidar")
    assert (t.affinity, t.base_prio, t.stack_bytes, t.caps) == (1, 2, 16384, "psram")
    first = mon.holds[0]
    assert first[0] == "lidar" and abs(first[1] / 1e6 - 300) < 1
    assert 2000 < (first[2] - first[1]) / 1e6 < 4000  # the whole bring-up in one hold
    fr = lidar.stats.frame_ns
    iv = [(b - a) / 1e6 for a, b in zip(fr, fr[1:], strict=False)]
    assert len(iv) >= 5 and statistics.median(iv) == pytest.approx(66.7, abs=1.5)  # 15 Hz
    assert lidar.stats.no_frame > 0  # 33 ms period, 66.7 ms frames: the poll times out too
    assert lidar.ok_.peek() and lidar.gen_.peek() == lidar.stats.frames
    g = list(lidar.grid_.peek())
    assert g[10] == pytest.approx(WallWorld.dist[10], abs=40)
    assert lidar.strip_.peek() == tuple(g[8 + c] for c in (0, 2, 4, 6))
    assert mon.longest("lidar", after_ns=first[2] + 1) > 30  # poll + 1.4 KB read, locked


def test_lidar_h2_fix_locks_per_transaction() -> None:
    k, lidar, mon = _lidar(FirmwareFixes(h2=True))
    assert lidar.stats.frames >= 5
    assert mon.longest("lidar") < 2.0
