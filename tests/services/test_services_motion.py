"""MotionService on a small rig (kernel + I2C bus + PCA9685 + TB6612): timing, H3, H4, H5."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from devices.i2c_bus import I2CBus
from devices.pca9685 import PCA9685
from devices.tb6612 import TB6612
from emu import Kernel
from emu.arduino import Wire, delay
from emu.choice import Strategy
from emu.detectors import default_detectors
from emu.freertos import vTaskDelay, vTaskDelete, xTaskCreatePinnedToCore
from services.board_power_lib import BoardPowerLib
from services.config.app_config import MotionRuntimeConfig
from services.config.robot_config import ROBOT_CONFIG
from services.core.bus_locks import I2C_LOCK, I2C_UNLOCK, create_i2c_mutex
from services.core.pose_bus import PoseBus
from services.fixes import FirmwareFixes
from services.motion_service import MotionService

STEP = 0.04  # max(0.01, slew_rate 2.0 / control_rate_hz 50)


class Motors:
    """The world side of the TB6612: records every change of the four signed duties."""

    def __init__(self) -> None:
        self.changes: list[tuple[int, tuple[float, ...]]] = []
        self.t = 0

    def advance_to(self, t_ns: int) -> None:
        self.t = max(self.t, t_ns)

    def set_motor_duties(self, d: tuple[float, ...]) -> None:
        self.changes.append((self.t, tuple(d)))

    def duties_at(self, t_ms: float) -> tuple[float, ...]:
        cur: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
        for t, d in self.changes:
            if t > t_ms * 1e6:
                break
            cur = d
        return cur


@dataclass
class Rig:
    """One run of MotionService with its surroundings."""

    k: Kernel
    motion: MotionService
    power: BoardPowerLib
    pose: PoseBus
    pca: PCA9685
    motors: Motors
    log: dict[str, Any] = field(default_factory=dict)


def run_rig(fixes: FirmwareFixes, until_ms: float,
            script: Callable[[Rig], None] | None = None, *, cfg: MotionRuntimeConfig | None = None,
            strategy: Strategy | None = None, monitors: tuple = (),
            auto_power: bool = False) -> Rig:
    """Boot a minimal firmware (I2C start, rail on, motion) and run ``script`` as a task."""
    k = Kernel(seed=0, strategy=strategy, monitors=monitors)
    bus = I2CBus("i2c0", freq_hz=400_000)
    pca = PCA9685()
    motors = Motors()
    tb = TB6612(pca, motors)
    bus.attach_device(pca)
    bus.attach(k)
    k.hw["i2c0"] = bus

    def rail(pin: int, level: int, t_ns: int) -> None:
        pca.set_power(bool(level), t_ns)
        tb.set_enabled(bool(level), t_ns)
    k.pins.add_listener(ROBOT_CONFIG.pins.sys_enable, rail)
    motion = MotionService(fixes)
    rig = Rig(k, motion, BoardPowerLib(), PoseBus(), pca, motors)

    def app_main() -> None:
        Wire.begin(5, 6)
        Wire.setClock(400_000)
        Wire.setTimeOut(100)
        create_i2c_mutex()
        rig.power.begin()
        motion.configure(cfg or MotionRuntimeConfig())
        motion.configure_auto_power(auto_power, 1200, 12)
        motion.start(rig.pose, rig.power)
        if script is not None:
            def body(_: Any) -> None:
                script(rig)
                vTaskDelete(None)
            xTaskCreatePinnedToCore(body, "script", 4096, None, 1, None, 1)
    k.run(app_main, until_ms=until_ms)
    return rig


def hog(ms: int, name: str = "hog", core: int = 0, prio: int = 4) -> None:
    """Start a task that holds g_i2cMutex for ``ms`` (a long bus user)."""
    def body(_: Any) -> None:
        I2C_LOCK(None)
        delay(ms)
        I2C_UNLOCK()
        vTaskDelete(None)
    xTaskCreatePinnedToCore(body, name, 2048, None, prio, None, core)


# ---------------------------------------------------------------------- timing


def test_motion_wakes_every_20_ms_and_on_every_command() -> None:
    def script(r: Rig) -> None:
        vTaskDelay(200)
        for _ in range(5):
            r.log.setdefault("cmd_ns", []).append(r.k.now_ns)
            r.motion.set_command_vec(0.3, 0.0, 0.0)
            vTaskDelay(3)
    r = run_rig(FirmwareFixes(), 400, script)
    wakes = r.motion.stats.wake_ns
    idle = [(b - a) / 1e6 for a, b in zip(wakes, wakes[1:], strict=False) if b < 190e6]
    assert idle and all(abs(g - 20.0) < 3.5 for g in idle[2:]), idle
    for t in r.log["cmd_ns"]:
        assert any(0 <= w - t <= 100_000 for w in wakes), "no wake right after a command"
    assert r.motion.stats.lock_timeouts == 0


def test_drive_mix_reaches_the_motors_with_slew() -> None:
    def script(r: Rig) -> None:
        vTaskDelay(100)
        r.motion.set_command_vec(0.5, 0.0, 0.0)
    r = run_rig(FirmwareFixes(), 800, script)
    br, fr, bl, fl = r.motors.duties_at(800)
    assert abs(br - 0.5) < 0.01 and abs(fr + 0.5) < 0.01
    assert abs(bl - 0.5) < 0.01 and abs(fl + 0.5) < 0.01
    ramp = [d[0] for t, d in r.motors.changes if t > 100e6]
    steps = [b - a for a, b in zip(ramp, ramp[1:], strict=False)]
    assert max(steps) <= STEP + 1e-3  # slew: one step per iteration


def test_unknown_direction_changes_nothing() -> None:
    def script(r: Rig) -> None:
        r.motion.set_command(1, 0.4)
        r.motion.set_command(9, 1.0)  # dir > 6: nothing stored
        r.log["cmd"] = r.motion.get_last_vec_cmd()
    r = run_rig(FirmwareFixes(), 50, script)
    assert r.log["cmd"][0] == float(r.log["cmd"][0]) and abs(r.log["cmd"][0] - 0.4) < 1e-6


# ---------------------------------------------------------------------- H3


def _ramp_with_hog(fixes: FirmwareFixes) -> list[float]:
    def script(r: Rig) -> None:
        vTaskDelay(100)
        r.motion.set_command_vec(1.0, 0.0, 0.0)
        vTaskDelay(150)
        hog(120)
    r = run_rig(fixes, 1200, script)
    return [d[0] for t, d in r.motors.changes if t > 100e6]


def test_h3_lock_timeout_advances_slew_then_output_jumps() -> None:
    """Faithful: iterations that lose the 50 ms lock still advance the slew state."""
    ramp = _ramp_with_hog(FirmwareFixes())
    jumps = [b - a for a, b in zip(ramp, ramp[1:], strict=False)]
    assert max(jumps) >= 2 * STEP - 1e-3, jumps


def test_h3_fix_rolls_slew_back() -> None:
    ramp = _ramp_with_hog(FirmwareFixes(h3=True))
    jumps = [b - a for a, b in zip(ramp, ramp[1:], strict=False)]
    assert max(jumps) <= STEP + 1e-3, jumps
    assert abs(ramp[-1] - 1.0) < 1e-3


def _reinit_under_hog(fixes: FirmwareFixes) -> Rig:
    def script(r: Rig) -> None:
        vTaskDelay(100)
        r.motion.set_command_vec(0.6, 0.0, 0.0)
        vTaskDelay(300)
        r.power.set_system_enabled(False)  # rail off: the PCA9685 loses power
        vTaskDelay(50)
        r.power.set_system_enabled(True)  # POR: asleep, outputs off
        hog(120, prio=5)
        r.motion.signal_power_restored()
        vTaskDelay(400)
        r.motion.set_command_vec(0.6, 0.0, 0.0)
    return run_rig(fixes, 1300, script)


def test_h3_reinit_lost_when_the_lock_times_out() -> None:
    """Faithful: the re-init flag is cleared before the 100 ms lock; driving stays dead."""
    r = _reinit_under_hog(FirmwareFixes())
    assert r.motion.stats.reinits_lost == 1
    assert r.motors.duties_at(1300) == (0.0, 0.0, 0.0, 0.0)
    assert r.motion.stats.writes > 40  # motion keeps writing to a sleeping chip


def test_h3_fix_retries_the_reinit() -> None:
    r = _reinit_under_hog(FirmwareFixes(h3=True))
    assert r.motion.stats.reinits >= 1
    assert abs(r.motors.duties_at(1300)[0] - 0.6) < 0.01


# ---------------------------------------------------------------------- H4


def _host_dies(fixes: FirmwareFixes) -> Rig:
    def script(r: Rig) -> None:
        vTaskDelay(100)
        r.motion.set_command_vec(0.5, 0.0, 0.0)  # then the host goes silent
    return run_rig(fixes, 1500, script)


def test_h4_no_deadman_in_wifi_mode() -> None:
    r = _host_dies(FirmwareFixes())
    assert abs(r.motors.duties_at(1500)[0] - 0.5) < 0.01
    assert r.motion.stats.deadman_stops == 0


def test_h4_fix_stops_after_teleop_timeout() -> None:
    r = _host_dies(FirmwareFixes(h4=True))
    assert r.motion.stats.deadman_stops == 1
    assert r.motors.duties_at(640) == (0.0, 0.0, 0.0, 0.0)  # 100 + 500 ms + <= 2 periods
    assert r.motors.duties_at(560)[0] > 0.4  # still driving before the timeout


# ---------------------------------------------------------------------- H5


class SlowWriter(Strategy):
    """Holds task 'writerA' 1 ms at each of its scheduling points (a preemption between stores)."""

    max_delay_us = 1000

    def choose(self, kind: str, n: int, task: Any, index: int) -> int:
        return 1000 if kind == "delay" and task is not None and task.name == "writerA" else 0


def _two_writers(fixes: FirmwareFixes, monitors: tuple = ()) -> Rig:
    def script(r: Rig) -> None:
        m = r.motion
        m.record_commands = True

        def writer_a(_: Any) -> None:
            vTaskDelay(100)
            m.set_command_vec(1.0, 1.0, 1.0)
            vTaskDelete(None)

        def writer_b(_: Any) -> None:
            while m.cmd_.cell("longitudinal").peek() != 1.0:  # A has begun its stores
                vTaskDelay(1)
            m.set_command_vec(-0.5, -0.5, -0.5)
            vTaskDelete(None)
        xTaskCreatePinnedToCore(writer_a, "writerA", 2048, None, 2, None, 0)
        xTaskCreatePinnedToCore(writer_b, "writerB", 2048, None, 5, None, 1)
    return run_rig(fixes, 300, script, strategy=SlowWriter(), monitors=monitors)


WHOLE = {(0.0, 0.0, 0.0), (1.0, 1.0, 1.0), (-0.5, -0.5, -0.5)}


def test_h5_torn_command_vector() -> None:
    """Faithful: a writer preempted between component stores leaves a field-wise mix."""
    dets = default_detectors(disable=["lockset", "task_wdt", "deadline"], stop="never")
    r = _two_writers(FirmwareFixes(), (dets,))
    seen = set(r.motion.stats.commands_seen)
    assert seen - WHOLE, seen
    races = [f for f in r.k.findings if f.kind == "race" and "MotionService.cmd_" in f.message]
    assert races


def test_h5_fix_vector_is_one_struct() -> None:
    dets = default_detectors(disable=["lockset", "task_wdt", "deadline"], stop="never")
    r = _two_writers(FirmwareFixes(h5=True), (dets,))
    seen = set(r.motion.stats.commands_seen)
    assert seen <= WHOLE and len(seen) >= 2, seen
    races = [f for f in r.k.findings if f.kind == "race" and "MotionService.cmd_" in f.message]
    assert not races, races[0].message
