"""Wall time per emulated second of the I2C chips and their driver stacks under normal load.

    python -m bench.devices_bench [--seconds 5] [--world fake|real]

Loads (firmware rates): BMI270 gyro reads at 200 Hz (BMI270Driver.read_yaw_deg, 60 ms lock),
VL53L5CX 8x8 frames at 15 Hz (LidarLib.get_grid(50) under a 60 ms lock, the loop aligned to the
frame clock at 67 ms so data is ready when it looks), PCA9685
motor updates at 50 Hz (MotionLib.drive, 12 writes, 50 ms lock). Each chip is measured alone,
then all three on one bus and one mutex, then with LidarService's real 33 ms loop (whose long
lock holds starve the others, as on the robot). Bring-up (config/firmware uploads) is timed
separately.
Printed figures only; nothing is asserted.
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable
from typing import Any

from devices.bmi270 import BMI270
from devices.i2c_bus import I2CBus
from devices.pca9685 import PCA9685
from devices.tb6612 import TB6612
from devices.vl53l5cx import VL53L5CX
from emu import Kernel
from emu.arduino import Wire, micros
from emu.freertos import (
    vTaskDelay,
    xSemaphoreCreateMutex,
    xTaskCreatePinnedToCore,
    xTaskDelayUntil,
    xTaskGetTickCount,
)
from services.drivers.bmi270_driver import BMI270Driver
from services.drivers.bus_lock import BusLock
from services.drivers.lidar_lib import LidarLib
from services.drivers.motion_lib import MotionConfig, MotionLib


class FakeWorld:
    """Constant turn, fixed ranges, motor sink: costs almost nothing, so chips are measured."""

    def advance_to(self, t_ns: int) -> None:
        pass

    def imu_truth(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        return (0.0, 0.0, math.radians(20.0)), (0.0, 0.0, 9.80665)

    def tof_truth(self) -> tuple[list[float], list[bool]]:
        return [300.0 + 10 * z for z in range(64)], [True] * 64

    def set_motor_duties(self, d: tuple[float, ...]) -> None:
        pass


def make_world(kind: str) -> Any:
    """The fake world or the project's pymunk world."""
    if kind == "real":
        from world.world import World
        return World.from_default()
    return FakeWorld()


Counters = dict[str, int]


def odom_task(lock: BusLock, n: Counters) -> Callable[[Any], None]:
    """200 Hz gyro reads after BMI270Driver.begin."""
    def task(_: Any) -> None:
        vTaskDelay(500)
        drv = BMI270Driver(lock=lock)
        while not drv.begin():
            vTaskDelay(1000)
        drv.set_invert(True)
        n["ready"] += 1
        yaw = [0.0]
        last = [xTaskGetTickCount()]
        prev = micros()
        while True:
            if drv.read_yaw_deg(yaw):
                n["gyro"] += 1
                now = micros()
                if now - prev > 50_000:
                    n["gaps"] += 1
                prev = now
            xTaskDelayUntil(last, 5)
    return task


def lidar_task(lock: BusLock, n: Counters, others: int, period_ms: int) -> Callable[[Any], None]:
    """LidarService-like: bring-up once the other chips are up, then get_grid(50) under the lock
    every `period_ms` (33: the firmware's loop, which holds the mutex ~90 % of the time)."""
    def task(_: Any) -> None:
        vTaskDelay(300)
        while n["ready"] < others:
            vTaskDelay(10)
        lib = LidarLib()
        lock.lock(None)
        ok = lib.begin(Wire)
        lib.set_ranging_frequency(30)
        lib.start()
        lock.unlock()
        n["ready"] += 1 if ok else 0
        g = [0] * 64
        last = [xTaskGetTickCount()]
        synced = period_ms < 66
        while True:
            if lock.lock(60):
                got = lib.get_grid(g, 50)
                lock.unlock()
                n["frames"] += 1 if got else 0
                if got and not synced:           # align the loop with the frame clock
                    last = [xTaskGetTickCount()]
                    synced = True
            xTaskDelayUntil(last, period_ms)
    return task


def motion_task(lock: BusLock, n: Counters) -> Callable[[Any], None]:
    """50 Hz drive updates after MotionLib.begin."""
    def task(_: Any) -> None:
        m = MotionLib(MotionConfig(pwmFreqHz=950, maxDuty01=1.0))
        lock.lock(None)
        m.begin()
        lock.unlock()
        n["ready"] += 1
        last = [xTaskGetTickCount()]
        i = 0
        while True:
            if lock.lock(50):
                m.drive(0.5 * math.sin(i / 50), 0.2, 0.1)
                lock.unlock()
                n["motor"] += 1
            i += 1
            xTaskDelayUntil(last, 20)
    return task


def bench(chips: tuple[str, ...], seconds: float, world_kind: str,
          lidar_period_ms: int = 66) -> dict[str, float]:
    """Bring up the chips, then time `seconds` of steady load."""
    world = make_world(world_kind)
    bus = I2CBus()
    if "bmi270" in chips:
        bus.attach_device(BMI270(world))
    if "vl53l5cx" in chips:
        bus.attach_device(VL53L5CX(world))
    if "pca9685" in chips:
        pca = bus.attach_device(PCA9685())
        TB6612(pca, world)  # type: ignore[arg-type]
    k = Kernel(seed=1)
    k.hw["i2c0"] = bus
    k.hw["world"] = world
    bus.attach(k)
    n: Counters = {"gyro": 0, "frames": 0, "motor": 0, "ready": 0, "gaps": 0}

    def app_main() -> None:
        Wire.begin(5, 6)
        Wire.setClock(400_000)
        Wire.setTimeOut(100)
        lock = BusLock(xSemaphoreCreateMutex())
        if "bmi270" in chips:
            xTaskCreatePinnedToCore(odom_task(lock, n), "odom", 6144, None, 3, None, 1)
        if "pca9685" in chips:
            xTaskCreatePinnedToCore(motion_task(lock, n), "motion", 10240, None, 3, None, 1)
        if "vl53l5cx" in chips:
            others = len(chips) - 1
            xTaskCreatePinnedToCore(lidar_task(lock, n, others, lidar_period_ms), "lidar",
                                    16384, None, 2, None, 1)

    w0 = time.perf_counter()
    t_up = (3000.0 if "vl53l5cx" not in chips else 6000.0 if len(chips) == 1 else 8000.0)
    k.run(app_main, until_ms=t_up)
    w1 = time.perf_counter()
    before = dict(n)
    tx0 = bus.n_transactions
    k.run(until_ms=t_up + seconds * 1000)
    w2 = time.perf_counter()
    k.close()
    per_s = {key: (n[key] - before[key]) / seconds
             for key in ("gyro", "frames", "motor", "gaps")}
    return {"bringup_wall_s": w1 - w0, "bringup_emu_s": t_up / 1000,
            "wall_per_emu_s": (w2 - w1) / seconds, "tx_per_s": (bus.n_transactions - tx0) / seconds,
            **per_s, "findings": len(k.findings)}


def main(argv: list[str] | None = None) -> None:
    """Print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0, help="emulated seconds of steady load")
    ap.add_argument("--world", choices=("fake", "real"), default="fake")
    a = ap.parse_args(argv)
    three = ("bmi270", "vl53l5cx", "pca9685")
    rows = [("bmi270", ("bmi270",), 67), ("vl53l5cx", ("vl53l5cx",), 67),
            ("pca9685", ("pca9685",), 67), ("all three", three, 67),
            ("all, fw 33ms", three, 33)]
    print(f"devices bench: {a.seconds:g} emulated s of steady load per row, world={a.world}")
    print(f"{'load':<11} {'wall ms/emu s':>13} {'x real time':>11} {'txn/s':>7} "
          f"{'gyro/s':>7} {'gaps/s':>6} {'frames/s':>8} {'motor/s':>7} "
          f"{'bring-up wall s (emu s)':>24}")
    for name, chips, period in rows:
        r = bench(chips, a.seconds, a.world, period)
        w = r["wall_per_emu_s"]
        print(f"{name:<11} {w * 1000:13.1f} {1 / w if w else float('inf'):11.0f} "
              f"{r['tx_per_s']:7.0f} {r['gyro']:7.1f} {r['gaps']:6.1f} {r['frames']:8.1f} "
              f"{r['motor']:7.1f} "
              f"{r['bringup_wall_s']:17.2f} ({r['bringup_emu_s']:.0f})")
    print("gaps/s: odom samples more than 50 ms after the previous one (not integrated). "
          "'all, fw 33ms': LidarService's own 33 ms loop, holding the I2C mutex through the "
          "data-ready wait (hazard H2)")


if __name__ == "__main__":
    main()
