"""LidarService: the `lidar` task polling the VL53L5CX into a spinlock-guarded 8x8 grid.

svc-lidar-pose.md section 3 (LidarService.cpp:5-97): task "lidar", 16 KiB PSRAM stack, priority
2, core 1. 300 ms start delay; the whole sensor bring-up inside one 200 ms-timeout take of
g_i2cMutex (~3 s hold), no retry; then vTaskDelayUntil(1000/hz = 33 ms): under a 60 ms lock,
get_grid polls data-ready every 1 ms for up to 50 ms and reads the ~1.4 KB result block, all while
holding the bus (H2). The sensor runs at 15 Hz, so the task falls behind its 33 ms period and
re-locks almost at once. Grid, strip, ok and generation are instrumented and copied under
``mux_``. Fix h2: the bus is locked per I2C transaction (a LockingWire) instead. Fix h20: the
sleep branch reports idle (and ranging stopped) only once its stop ran under the bus lock; on a
lock timeout it tries again on its next pass.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from emu.arduino import Wire
from emu.freertos import (
    pdMS_TO_TICKS,
    portENTER_CRITICAL,
    portEXIT_CRITICAL,
    portMUX_TYPE,
    vTaskDelay,
    vTaskDelayUntil,
    xTaskGetTickCount,
)
from emu.kernel import current_kernel
from emu.shared import Shared, shared_field
from services.config.robot_config import VL53L5CX
from services.core.bus_locks import I2C_LOCK, I2C_UNLOCK, LockingWire
from services.costs import cost
from services.drivers.lidar_lib import LidarLib
from services.fixes import FAITHFUL, FirmwareFixes
from services.util.task_util import STACK_KB, CreateTaskPSRAM

TASK_NAME = "lidar"
TASK_STACK = STACK_KB(16)
TASK_PRIO = 2
TASK_CORE = 1
START_DELAY_MS = 300
LOCK_INIT_MS = 200
LOCK_FRAME_MS = 60
LOCK_STOP_MS = 100
DATA_READY_TIMEOUT_MS = 50
SLEEP_POLL_MS = 10
FALLBACK_PERIOD_MS = 50
ZONES = 64
STRIP_COLS = (0, 2, 4, 6)
# LidarService.cpp:19-28: fov, x, y, z offsets, yaw offset, flip_lr; azimuth scale/offset
MOUNT_CALIB = (VL53L5CX.fov_deg, VL53L5CX.mount_offset_x_mm, 0.0, VL53L5CX.mount_offset_z_mm,
               0.0, False)
AZIMUTH = (VL53L5CX.azimuth_scale, 0.0)
FIX_LOCK_MS = 60  # fix h2: per-transaction lock timeout of the frame path
FIX_INIT_LOCK_MS = 5000  # fix h2: per-transaction lock timeout of the bring-up


@dataclass
class LidarStats:
    """Test-side counters (not firmware state)."""

    frames: int = 0
    lock_timeouts: int = 0
    no_frame: int = 0
    frame_ns: list[int] = field(default_factory=list)
    hold_ns: list[int] = field(default_factory=list)


class LidarService:
    """The lidar task and its snapshot accessors (LidarService.h)."""

    sleep_requested_ = shared_field(False, name="LidarService.sleepRequested_")
    idle_ = shared_field(False, name="LidarService.idle_")
    sensor_started_ = shared_field(False, name="LidarService.sensorStarted_")

    def __init__(self, fixes: FirmwareFixes = FAITHFUL) -> None:
        self.fixes = fixes
        self.lib = LidarLib()
        self.mux_ = portMUX_TYPE("LidarService.mux_")
        self.grid_: Shared[tuple[int, ...]] = Shared("LidarService.grid_", (0,) * ZONES)
        self.strip_: Shared[tuple[int, ...]] = Shared("LidarService.strip_", (0,) * 4)
        self.ok_: Shared[bool] = Shared("LidarService.ok_", False)
        self.gen_: Shared[int] = Shared("LidarService.gen_", 0)
        self.row_ = 3
        self.hz_ = 15
        self.task: Any = None
        self.wire: Any = None
        self.stats = LidarStats()

    def start(self, row: int = 1, hz: int = 30) -> bool:
        """Store row and rate and create the lidar task."""
        self.row_ = row
        self.hz_ = hz
        out: list[Any] = [None]
        ok = CreateTaskPSRAM(self._task, TASK_NAME, TASK_STACK, None, TASK_PRIO, TASK_CORE, out)
        self.task = out[0]
        return ok

    # ---- the task -------------------------------------------------------------------------
    def _lock(self, ms: int) -> bool:
        return True if self.fixes.h2 else I2C_LOCK(ms)

    def _unlock(self) -> None:
        if not self.fixes.h2:
            I2C_UNLOCK()

    def _task(self, _arg: Any) -> None:
        vTaskDelay(pdMS_TO_TICKS(START_DELAY_MS))
        self.wire = LockingWire(Wire, FIX_INIT_LOCK_MS) if self.fixes.h2 else Wire
        ok = False
        if self._lock(LOCK_INIT_MS):
            ok = self.lib.begin(self.wire)
            if ok:
                lib = self.lib
                lib.set_row(self.row_)
                lib.set_ranging_frequency(self.hz_)
                lib.set_calibration(*MOUNT_CALIB)
                lib.set_azimuth_straightening(*AZIMUTH)
                lib.set_use_lut(False)
                lib.start()
                self.sensor_started_ = True
            self._unlock()
        portENTER_CRITICAL(self.mux_)
        self.ok_.set(ok)
        portEXIT_CRITICAL(self.mux_)
        if self.fixes.h2:
            self.wire.timeout_ms = FIX_LOCK_MS
        last = [xTaskGetTickCount()]
        period = pdMS_TO_TICKS(1000 // self.hz_) if self.hz_ > 0 else FALLBACK_PERIOD_MS
        g = [0] * ZONES
        k = current_kernel()
        st = self.stats
        while True:
            if self.sleep_requested_:
                self._sleep_branch()
                continue
            self.idle_ = False
            got = False
            if self._lock(LOCK_FRAME_MS):
                t0 = k.now_ns
                got = self.lib.get_grid(g, DATA_READY_TIMEOUT_MS)
                if got:
                    cost("lidar.parse")
                self._unlock()
                if not self.fixes.h2:
                    st.hold_ns.append(k.now_ns - t0)
            else:
                st.lock_timeouts += 1
            if got:
                row = self.lib.row()
                strip = tuple(g[row * 8 + c] for c in STRIP_COLS)
                cost("lidar.publish")
                portENTER_CRITICAL(self.mux_)
                self.strip_.set(strip)
                self.grid_.set(tuple(g))
                self.ok_.set(True)
                self.gen_.set((self.gen_.get() + 1) & 0xFFFFFFFF)
                portEXIT_CRITICAL(self.mux_)
                st.frames += 1
                st.frame_ns.append(k.now_ns)
            else:
                st.no_frame += 1
            vTaskDelayUntil(last, period)

    def _sleep_branch(self) -> None:
        stopped = not self.sensor_started_
        if self.sensor_started_:
            if self._lock(LOCK_STOP_MS):
                self.lib.stop()
                self._unlock()
                stopped = True
        if stopped or not self.fixes.h20:  # [H20] stopped and idle even if the stop timed out
            self._clear_outputs()
            self.idle_ = True
        vTaskDelay(pdMS_TO_TICKS(SLEEP_POLL_MS))

    # ---- accessors (copies under the spinlock) --------------------------------------------
    def get_grid(self, out: list[int]) -> bool:
        """Copy the 64 zones into ``out``; returns ok."""
        portENTER_CRITICAL(self.mux_)
        g = self.grid_.get()
        ok = self.ok_.get()
        portEXIT_CRITICAL(self.mux_)
        out[:ZONES] = g
        return bool(ok)

    def get_strip(self, out: list[int]) -> bool:
        """Copy the 4-value strip into ``out``; returns ok."""
        portENTER_CRITICAL(self.mux_)
        s = self.strip_.get()
        ok = self.ok_.get()
        portEXIT_CRITICAL(self.mux_)
        out[:4] = s
        return bool(ok)

    def generation(self) -> int:
        """Frames published so far (u32)."""
        portENTER_CRITICAL(self.mux_)
        g = self.gen_.get()
        portEXIT_CRITICAL(self.mux_)
        return g

    def row(self) -> int:
        """The strip row."""
        return self.row_

    def hz(self) -> int:
        """The requested rate (30)."""
        return self.hz_

    def request_sleep(self) -> None:
        """Sticky sleep request: ranging stopped, task parked."""
        self.sleep_requested_ = True

    suspend = request_sleep

    def is_idle(self) -> bool:
        """Parked after a sleep request."""
        return bool(self.idle_)

    def _clear_outputs(self) -> None:
        """Ranging stopped: no data any more (ok false, strip zeroed under the spinlock)."""
        self.sensor_started_ = False
        portENTER_CRITICAL(self.mux_)
        self.ok_.set(False)
        self.strip_.set((0,) * 4)
        portEXIT_CRITICAL(self.mux_)

    def stop_sensor(self) -> None:
        """Stop ranging (100 ms lock) and clear ok and the strip; no restart path."""
        if self._lock(LOCK_STOP_MS):
            self.lib.stop()
            self._unlock()
        self._clear_outputs()
