"""OdomService: the `odom` task turning BMI270 gyro Z into the PoseBus yaw at 200 Hz.

svc-motion-odom.md section 1 (OdomService.cpp:4-95): task "odom", 6 KiB PSRAM stack, priority 3,
core 1; 500 ms start delay; BMI270 init retried after 20 x 50 ms; then vTaskDelayUntil every
1000/hz ms: read_yaw_deg (60 ms bus-lock timeout inside the driver) and, on success, PoseBus
get -> yaw -> update in two critical sections (H13). The driver's state is declared shared
(an instrumented subclass) because other tasks reach it through correct_yaw_rad and recalibrate_bias
without a lock (H12). Fix options: h2 (the driver's gap guard widened to 0.5 s), h12 (a driver
mutex around every driver call and the imuReady_ flag), h13 (one-section yaw publish).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from emu.arduino import Serial
from emu.freertos import (
    pdMS_TO_TICKS,
    portMAX_DELAY,
    vQueueAddToRegistry,
    vTaskDelay,
    vTaskDelayUntil,
    xSemaphoreCreateMutex,
    xSemaphoreGive,
    xSemaphoreTake,
    xTaskGetTickCount,
)
from emu.kernel import current_kernel
from emu.shared import shared_field
from emu.trace import markers
from services.core.bus_locks import I2CBusLock
from services.core.pose_bus import PoseBus
from services.costs import cost
from services.drivers.bmi270_driver import BMI270Driver
from services.fixes import FAITHFUL, FirmwareFixes
from services.util.task_util import STACK_KB, CreateTaskPSRAM

TASK_NAME = "odom"
TASK_STACK = STACK_KB(6)
TASK_PRIO = 3
TASK_CORE = 1
START_DELAY_MS = 500
RETRY_STEPS = 20
RETRY_STEP_MS = 50
SLEEP_POLL_MS = 10
NOT_READY_RETRY_MS = 100
FALLBACK_PERIOD_MS = 4
ACCEL_NOT_READY_G = 9.9
FIX_MAX_GAP_S = 0.5  # fix h2: gaps up to this are integrated with the current rate
PHASE_MARKER = "phase"  # robot.run_summary.PHASE_MARKER
PHASE_INIT = "init+calib"  # 500 ms, BMI270 init (5 s lock wait), 300 bias samples
PHASE_LOOP = "periodic"  # the 5 ms vTaskDelayUntil loop


def _s(name: str, default: Any) -> Any:
    return shared_field(default, name=f"BMI270Driver.{name}")


class SharedBMI270Driver(BMI270Driver):
    """BMI270Driver with its state declared shared, so every load and store is reported."""

    started = _s("started", False)
    invert = _s("invert", False)
    offset_deg = _s("offset_deg", 0.0)
    bias_z = _s("bias_z", 0.0)
    filt = _s("filt", 0.0)
    yaw_int = _s("yaw_int", 0.0)
    prev_gz = _s("prev_gz", 0.0)
    prev_valid = _s("prev_valid", False)
    last_us = _s("last_us", 0)
    gx = _s("gx", 0.0)
    gy = _s("gy", 0.0)
    gz = _s("gz", 0.0)
    ax = _s("ax", 0.0)
    ay = _s("ay", 0.0)


@dataclass
class OdomStats:
    """Test-side counters (not firmware state): reads, failures, publish times."""

    reads: int = 0
    read_failures: int = 0
    publish_ns: list[int] = field(default_factory=list)

    def gaps_ms(self) -> list[float]:
        """Intervals between consecutive publications, in ms."""
        p = self.publish_ns
        return [(b - a) / 1e6 for a, b in zip(p, p[1:], strict=False)]


class OdomService:
    """The odom task and its correction hooks (OdomService.h)."""

    sleep_requested_ = shared_field(False, name="OdomService.sleepRequested_")
    idle_ = shared_field(False, name="OdomService.idle_")
    imu_ready_ = shared_field(False, name="OdomService.imuReady_")

    def __init__(self, fixes: FirmwareFixes = FAITHFUL) -> None:
        self.fixes = fixes
        self.imu = SharedBMI270Driver(lock=I2CBusLock())
        if fixes.h2:
            self.imu.max_dt_s = FIX_MAX_GAP_S  # the gap guard integrates gaps up to 0.5 s
        self.bus: PoseBus | None = None
        self.hz = 0
        self.task: Any = None
        self.drv_mtx_: Any = None
        self.stats = OdomStats()
        self.ready_ns: int | None = None  # emulator side: when imuReady_ was set

    # ---- start ----------------------------------------------------------------------------
    def start(self, bus: PoseBus, hz: int) -> bool:
        """Create the odom task publishing into ``bus`` at ``hz`` (main.cpp passes 200)."""
        self.bus = bus
        self.hz = hz
        if self.fixes.h12:
            self.drv_mtx_ = xSemaphoreCreateMutex()
            vQueueAddToRegistry(self.drv_mtx_, "OdomService.drvMtx_ (fix h12)")
        out: list[Any] = [None]
        ok = CreateTaskPSRAM(self._task, TASK_NAME, TASK_STACK, None, TASK_PRIO, TASK_CORE, out)
        self.task = out[0]
        return ok

    # ---- driver mutex (fix h12) -----------------------------------------------------------
    def _drv_lock(self) -> None:
        if self.drv_mtx_ is not None:
            xSemaphoreTake(self.drv_mtx_, portMAX_DELAY)

    def _drv_unlock(self) -> None:
        if self.drv_mtx_ is not None:
            xSemaphoreGive(self.drv_mtx_)

    # ---- the task -------------------------------------------------------------------------
    def _task(self, _arg: Any) -> None:
        markers.instant(PHASE_MARKER, phase=PHASE_INIT)  # emulator side: the run summary's rows
        vTaskDelay(pdMS_TO_TICKS(START_DELAY_MS))
        self._init_loop()
        markers.instant(PHASE_MARKER, phase=PHASE_LOOP)
        last = [xTaskGetTickCount()]
        period = pdMS_TO_TICKS(1000 // self.hz) if self.hz > 0 else FALLBACK_PERIOD_MS
        while True:
            if self.sleep_requested_:
                self.idle_ = True
                vTaskDelay(pdMS_TO_TICKS(SLEEP_POLL_MS))
                continue
            if not self.imu_ready_:  # unreachable: nothing clears imuReady_ (spec 1.4 step 2)
                if not self._begin():
                    vTaskDelay(pdMS_TO_TICKS(NOT_READY_RETRY_MS))
                    continue
            self._sample()
            vTaskDelayUntil(last, period)

    def _init_loop(self) -> None:
        while True:
            if self.sleep_requested_:
                self.idle_ = True
                vTaskDelay(pdMS_TO_TICKS(SLEEP_POLL_MS))
                continue
            if self._begin():
                return
            Serial.println("[Odom] BMI270 init FAILED")
            for _ in range(RETRY_STEPS):
                if self.sleep_requested_:
                    break
                vTaskDelay(pdMS_TO_TICKS(RETRY_STEP_MS))

    def _begin(self) -> bool:
        self._drv_lock()
        ok = self.imu.begin()
        if ok:
            self.imu.set_invert(True)
            assert self.bus is not None
            self.imu.set_offset_deg(self.bus.get().yaw_rad * 180.0 / math.pi)
            self.imu_ready_ = True  # (fix h12: published under the driver mutex)
        self._drv_unlock()
        if ok:
            self.ready_ns = current_kernel().now_ns
            Serial.println("[Odom] BMI270 init OK")
        return ok

    def _sample(self) -> None:
        yaw_deg = [0.0]
        self._drv_lock()
        ok = self.imu.read_yaw_deg(yaw_deg)
        self._drv_unlock()
        self.stats.reads += 1
        if not ok:
            self.stats.read_failures += 1
            return
        cost("odom.integrate")
        bus = self.bus
        assert bus is not None
        yaw_rad = yaw_deg[0] * math.pi / 180.0
        if self.fixes.h13:
            cost("odom.publish")
            bus.update_yaw(yaw_rad)
        else:
            p = bus.get()
            cost("odom.publish")
            p.yaw_rad = yaw_rad
            bus.update(p)
        self.stats.publish_ns.append(current_kernel().now_ns)

    # ---- hooks and accessors (OdomService.h:16-29) ----------------------------------------
    def correct_yaw_rad(self, target: float) -> None:
        """Shift the yaw offset so the next published yaw is ~target (runs in the caller)."""
        self._drv_lock()  # (fix h12: imuReady_ is read under the driver mutex too)
        if not self.imu_ready_ or self.bus is None:
            self._drv_unlock()
            return
        d = (target - self.bus.get().yaw_rad) * 180.0 / math.pi
        while d > 180.0:
            d -= 360.0
        while d < -180.0:
            d += 360.0
        self.imu.set_offset_deg(self.imu.get_offset_deg() + d)
        self._drv_unlock()

    def recalibrate_bias(self) -> bool:
        """200-sample bias recalibration in the caller's task (~1 s, blocking)."""
        self._drv_lock()
        ok = bool(self.imu_ready_) and self.imu.recalibrate_bias()
        self._drv_unlock()
        return ok

    def _read(self, fn: Any, not_ready: float) -> float:
        self._drv_lock()
        v = fn() if self.imu_ready_ else not_ready
        self._drv_unlock()
        return v

    def get_gyro_bias_dps(self) -> float:
        """Bias estimate, 0 if not ready."""
        return self._read(self.imu.get_bias_dps, 0.0)

    def get_gyro_filt_dps(self) -> float:
        """Filtered rate, 0 if not ready."""
        return self._read(self.imu.get_filt_dps, 0.0)

    def get_accel_horiz_mag_g(self) -> float:
        """Horizontal accel magnitude of the last read, 9.9 if not ready."""
        return self._read(self.imu.get_accel_horiz_mag_g, ACCEL_NOT_READY_G)

    def request_sleep(self) -> None:
        """Sticky sleep request: the task parks on its next pass."""
        self.sleep_requested_ = True

    suspend = request_sleep

    def is_idle(self) -> bool:
        """The task has parked after a sleep request."""
        return bool(self.idle_)

    def is_ready(self) -> bool:
        """The BMI270 init succeeded."""
        self._drv_lock()
        ready = bool(self.imu_ready_)
        self._drv_unlock()
        return ready

    def prepare_for_sleep(self) -> bool:
        """BMI270 to configuration mode (true if not ready: nothing written)."""
        self._drv_lock()
        ok = self.imu.sleep() if self.imu_ready_ else True
        self._drv_unlock()
        return ok
