"""H20: sleep and idle logic that cannot work (firmware-locking.md H20, firmware-tasks.md 7).

1. The minimal sleep boot's first check is the debouncer's first call, never "stable": with the
   switch at SLEEP the robot reboots every ~0.3 s for ever, and the PCA9685 keeps the outputs
   the motion task last wrote (the motors drive through every reboot). Fix h20 seeds the
   debouncer and asks it until the level was held 80 ms: the minimal boot goes on to sleep the
   PCA9685, drop the rail and deep-sleep.
2. Loop's gyro recalibration keys on motion's sleep-quiesced flag: it never runs. Fix h20 keys it
   on the commands (none non-zero for 3 s), once per idle period. It then runs in loopTask while
   odom integrates, which makes H12 reachable: the race detectors report the BMI270 driver state
   (the torn sample) with h20 alone, nothing with h20 + h12.
3. The motion and lidar sleep branches report idle even when their stop timed out on the bus
   (latent: nothing requests sleep). Fix h20 reports idle only once the stop ran.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import pytest

from devices.vl53l5cx import VL53L5CX
from emu.arduino import delay
from emu.freertos import vTaskDelay
from robot.assembly import build_robot
from robot.robot_explore import KNOWN_FINDINGS, robot_detectors
from services.config.robot_config import ROBOT_CONFIG
from services.core.bus_locks import I2C_LOCK, I2C_UNLOCK
from services.fixes import FirmwareFixes
from services.lidar_service import LidarService
from services.net.ws_text import text_vector
from tests.services.test_services_motion import Rig, hog, run_rig
from tests.services.test_services_odom_lidar import WallWorld, boot, task
from world.scenario import default_scenario

MS = 1_000_000
MODE1_SLEEP = 0x10
SLEEP_ENTRY = ["[BugBot] I2C mutex recreated", "[BugBot] actuators off",
               "[BugBot] BMI270 sleep OK", "[BugBot] PCA9685 sleep OK",
               "[BugBot] system power enabled=0", "[BugBot] deep sleep wake on GPIO2 HIGH",
               "[BugBot] Flip switch back to RUN to wake.", "[BugBot] I2C shutdown complete"]


def _scenario() -> Any:
    return dataclasses.replace(default_scenario(), timeline=())


# ---------------------------------------------------------------------- 1. the minimal boot


def _switch_to_sleep_while_driving(fixes: FirmwareFixes) -> dict[str, Any]:
    """The host turns the robot; at 3 s the switch goes to SLEEP; what is left at 5 s."""
    r = build_robot(_scenario(), fixes=fixes)
    try:
        for i in range(17):
            r.net.inject(text_vector(0, 0, 0.5), 1, at_ms=2500 + 30 * i)
        r.run(until_ms=3000)
        r.kernel.pins.set_driver(ROBOT_CONFIG.pins.sleep_toggle, lambda: 0)
        r.run(until_ms=4000)
        p0 = r.world.pose()
        r.run(until_ms=5000)
        return {"log": list(r.kernel.log), "boots": r.kernel.boot_count,
                "rail": r.kernel.pins.read(ROBOT_CONFIG.pins.sys_enable),
                "mode1": r.pca9685.regs.values[0], "duties": r.motors.duties,
                "turned_deg": math.degrees(abs(r.world.pose().yaw_rad - p0.yaw_rad))}
    finally:
        r.close()


def test_faithful_sleep_switch_reboots_for_ever_with_the_motors_driven() -> None:
    out = _switch_to_sleep_while_driving(FirmwareFixes(h2=True))
    assert out["boots"] >= 4  # a reboot every ~0.3 s from ~3.1 s on
    assert out["log"].count("[BugBot] sleep toggle not stable LOW on minimal boot, aborting") \
        == out["boots"]
    assert out["rail"] == 1 and not out["mode1"] & MODE1_SLEEP
    assert any(out["duties"]) and out["turned_deg"] > 10  # still turning after the last command


def test_fix_h20_minimal_boot_sleeps_the_pca9685_and_drops_the_rail() -> None:
    out = _switch_to_sleep_while_driving(FirmwareFixes(h2=True, h20=True))
    assert out["boots"] == 1  # one sleep reboot, then deep sleep
    log = out["log"]
    at = log.index("[BugBot] minimal sleep-entry boot")
    assert log[at + 1:] == SLEEP_ENTRY
    assert out["rail"] == 0 and out["mode1"] & MODE1_SLEEP
    assert not any(out["duties"]) and out["turned_deg"] == 0.0


def test_fix_h20_minimal_boot_aborts_when_the_switch_is_back_at_run() -> None:
    r = build_robot(_scenario(), fixes=FirmwareFixes(h2=True, h20=True))
    pin = ROBOT_CONFIG.pins.sleep_toggle
    try:
        r.run(until_ms=3000)
        r.kernel.pins.set_driver(pin, lambda: 0)
        r.run(until_ms=3200)  # the sleep reboot has started
        assert r.kernel.boot_count == 1
        r.kernel.pins.set_driver(pin, lambda: 1)  # back to RUN before the 80 ms are over
        r.run(until_ms=4000)
        log = list(r.kernel.log)
    finally:
        r.close()
    assert log[log.index("[BugBot] minimal sleep-entry boot") + 1] == \
        "[BugBot] sleep toggle not stable LOW on minimal boot, aborting"
    assert "[BugBot] actuators off" not in log


# ---------------------------------------------------------------------- 2. the recalibration


def _recal_run(fixes: FirmwareFixes) -> tuple[list[str], list[Any]]:
    r = build_robot(_scenario(), fixes=fixes, monitors=[robot_detectors(stop="never")])
    try:
        r.run(until_ms=5300)  # the IMU is ready at ~3.1 s: the robot was never commanded
        fs = [f for f in r.kernel.findings if f.kind in ("race", "lockset", "atomicity")]
        return list(r.kernel.log), fs
    finally:
        r.close()


def _imu(fs: list[Any], kinds: tuple[str, ...] = ("race",)) -> set[str]:
    """Names of the BMI270 driver / odom fields the detectors report (data races by default:
    the lockset detector also flags the driver's construction in loopTask, faithful too)."""
    return {f.message.split("'")[1] for f in fs if f.kind in kinds
            and ("'BMI270Driver." in f.message or "'OdomService." in f.message)}


def test_faithful_idle_recalibration_never_runs() -> None:
    log, fs = _recal_run(FirmwareFixes(h2=True))
    assert not [ln for ln in log if ln.startswith("[BMI270] bias recal")]
    assert not _imu(fs)


def test_fix_h20_recalibration_runs_in_loop_and_exposes_h12() -> None:
    """h20 alone: loopTask's recalibration reads the sample struct odom reads (torn sample) and
    rewrites bias/filter behind odom's back; the H12 known finding names them."""
    log, fs = _recal_run(FirmwareFixes(h2=True, h20=True))
    names = _imu(fs)
    assert {"BMI270Driver.gx", "BMI270Driver.gz", "OdomService.imuReady_"} <= names
    h12 = next(k for k in KNOWN_FINDINGS if k.name == "H12")
    from emu.detectors.base import accepted
    torn = [f for f in fs if "'BMI270Driver.gz'" in f.message and f.kind == "race"]
    assert torn and all(accepted(f, h12.rules) for f in torn)
    assert all("'odom'" in f.message and "'loopTask'" in f.message for f in torn)


def test_fix_h20_with_h12_recalibrates_without_a_race() -> None:
    log, fs = _recal_run(FirmwareFixes(h2=True, h20=True, h12=True))
    recal = [ln for ln in log if ln.startswith("[BMI270] bias recal")]
    assert len(recal) == 1 and recal[0].endswith("(n=200)")  # once for this idle period
    assert not _imu(fs, ("race", "lockset", "atomicity"))


def test_fix_h20_recalibration_is_once_per_idle_period() -> None:
    r = build_robot(_scenario(), fixes=FirmwareFixes(h2=True, h20=True, h12=True))
    try:
        r.run(until_ms=5000)  # first idle period (since boot): one recalibration
        fw = r.app.firmware
        n0 = sum(ln.startswith("[BMI270] bias recal") for ln in r.kernel.log)
        r.net.inject(text_vector(0.4, 0, 0), 1, at_ms=5100)
        r.net.inject(text_vector(0.0, 0, 0), 1, at_ms=5300)
        r.run(until_ms=8200)  # not yet 3 s after the command
        n1 = sum(ln.startswith("[BMI270] bias recal") for ln in r.kernel.log)
        r.run(until_ms=10500)
        n2 = sum(ln.startswith("[BMI270] bias recal") for ln in r.kernel.log)
        assert fw.recal_for_cmd_ms == fw.motion.last_non_zero_cmd_ms_ == 5100
    finally:
        r.close()
    assert (n0, n1, n2) == (1, 1, 2)


# ---------------------------------------------------------------------- 3. the sleep branches


def _motion_sleep_under_a_bus_hog(fixes: FirmwareFixes) -> Rig:
    """Drive, then hold the bus 300 ms and request sleep 10 ms into the hold."""
    def script(r: Rig) -> None:
        vTaskDelay(100)
        r.motion.set_command_vec(0.8, 0.0, 0.0)
        vTaskDelay(200)
        hog(300, core=1, prio=4)
        vTaskDelay(10)
        r.log["req_ms"] = r.k.now_ns / MS
        r.motion.request_sleep()
        while not r.motion.is_idle():
            vTaskDelay(1)
        r.log["idle_ms"] = r.k.now_ns / MS
        r.log["duties_at_idle"] = r.motors.duties_at(r.k.now_ns / MS)
    return run_rig(fixes, 800, script)


def test_faithful_motion_reports_idle_with_the_motors_still_driven() -> None:
    r = _motion_sleep_under_a_bus_hog(FirmwareFixes())
    assert r.log["idle_ms"] - r.log["req_ms"] < 150  # the 100 ms lock timed out: "idle"
    assert any(r.log["duties_at_idle"])  # the stop was never written


def test_fix_h20_motion_idle_only_after_the_stop() -> None:
    r = _motion_sleep_under_a_bus_hog(FirmwareFixes(h20=True))
    assert r.log["idle_ms"] - r.log["req_ms"] > 280  # after the hog released the bus
    assert not any(r.log["duties_at_idle"])


def _lidar_sleep_under_a_bus_hog(fixes: FirmwareFixes) -> dict[str, Any]:
    out: dict[str, Any] = {}

    def extra(lidar: LidarService) -> None:
        def body() -> None:
            vTaskDelay(4000)  # ranging since ~3.3 s
            I2C_LOCK(None)
            lidar.request_sleep()
            delay(300)  # the sleep branch's 100 ms stop lock times out meanwhile
            out["idle_while_held"] = lidar.is_idle()
            out["ranging_while_held"] = lidar.lib.started()
            I2C_UNLOCK()
            vTaskDelay(50)
            out["idle_after"] = lidar.is_idle()
            out["ranging_after"] = lidar.lib.started()
        task(body, "hog", 1, 4)

    def start(_: Any) -> LidarService:
        s = LidarService(fixes)
        s.start(1, 30)
        return s
    boot([VL53L5CX(WallWorld())], start, 4500, extra=extra)
    return out


@pytest.mark.parametrize("h20", [False, True])
def test_h20_lidar_sleep_branch_idle_only_after_the_stop(h20: bool) -> None:
    out = _lidar_sleep_under_a_bus_hog(FirmwareFixes(h20=h20))
    assert out["ranging_while_held"] and out["idle_after"]
    if h20:  # idle only once the stop ran (retried after the timeout)
        assert not out["idle_while_held"] and not out["ranging_after"]
    else:  # idle and flagged stopped at the timeout: never retried, it ranges on [H20]
        assert out["idle_while_held"] and out["ranging_after"]
