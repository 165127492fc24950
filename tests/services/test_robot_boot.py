"""The whole robot (robot.assembly.build_robot): boot sequence, task rates, telemetry, H2 and H4.

Two 28 s runs are shared by the module, both with a steady turn from 18.5 s to 27 s (after the
faithful build's odom has finished its bias calibration): the faithful firmware, and the build
with fix h2, which also gets host commands at 5-6 s (drive, then stop).

Whether odom's publish gaps land just under or just over the 50 ms gap guard depends on the phase
of its 5 ms grid against the ToF frame clock and motion's wakes (the spec's "timing-dependent"):
in the runs measured here the faithful build either keeps its gaps at ~49 ms (yaw intact) or at
~53 ms (half the turn lost), and early host commands move it from one mode to the other. The
faithful scenario below is one that shows the loss; the fix removes the gaps in both.
"""

from __future__ import annotations

import dataclasses
import math
import statistics
from dataclasses import dataclass, field
from typing import Any

import pytest

from emu.arduino import feed_serial
from robot.assembly import HOST_CLIENT, Robot, build_robot
from services.config.config_shell import HELP_LINES
from services.fixes import FirmwareFixes
from services.main import Firmware
from services.net.ws_codec import decode_outgoing
from services.net.ws_packets import PosePacket
from services.net.ws_text import BatteryText
from tests.services.mutex_holds import MutexHolds
from world.scenario import ControlCommand, TimelineEntry, VectorCommand, default_scenario

END_MS = 28_000
TURN_FROM_MS, TURN_TO_MS = 18_500, 27_000
COMMANDS_MS = (5000, 5200, 5400, 6000)


class BusWatch(MutexHolds):
    """g_i2cMutex holds and failed takes per task; task creation order."""

    def __init__(self) -> None:
        super().__init__()
        self.created: list[Any] = []

    def task_create(self, t_ns: int, task: Any, parent: Any) -> None:
        self.created.append((t_ns, task))


@dataclass
class Run:
    robot: Robot
    watch: BusWatch
    fw: Firmware
    true_turn_deg: float = 0.0
    bus_turn_deg: float = 0.0
    log: list[tuple[float, str]] = field(default_factory=list)

    def line_ms(self, text: str) -> float:
        return next(t for t, line in self.log if text in line)


def scenario(commands: bool) -> Any:
    timeline = (
        TimelineEntry(COMMANDS_MS[0], VectorCommand(0.3, 0.0, 0.0)),
        TimelineEntry(COMMANDS_MS[1], VectorCommand(0.3, 0.0, 0.0)),
        TimelineEntry(COMMANDS_MS[2], ControlCommand(1, 0.3)),
        TimelineEntry(COMMANDS_MS[3], ControlCommand(0, 0.0)),
    ) if commands else ()
    timeline += (
        TimelineEntry(TURN_FROM_MS, VectorCommand(0.0, 0.0, 0.25)),
        TimelineEntry(TURN_TO_MS, VectorCommand(0.0, 0.0, 0.0)),
    )
    return dataclasses.replace(default_scenario(), duration_ms=END_MS, timeline=timeline)


def run_robot(fixes: FirmwareFixes, commands: bool) -> Run:
    watch = BusWatch()
    # the shipped firmware (main.cpp): its boot log and IMU-only pose; the seed profile's flows
    # are tests/robot/test_seed_flows.py
    robot = build_robot(scenario(commands), fixes=fixes, monitors=[watch], profile="shipped")
    robot.run(until_ms=TURN_FROM_MS - 100)
    fw = robot.app.firmware
    wrap = lambda a: (a + math.pi) % (2 * math.pi) - math.pi  # noqa: E731
    pt, pb = robot.world.pose().yaw_rad, fw.pose.peek().yaw_rad
    at = ab = 0.0
    t = TURN_FROM_MS - 100
    while t < END_MS:
        t += 50
        robot.run(until_ms=t)
        yt, yb = robot.world.pose().yaw_rad, fw.pose.peek().yaw_rad
        at += wrap(yt - pt)
        ab += wrap(yb - pb)
        pt, pb = yt, yb
    k = robot.kernel
    r = Run(robot, watch, fw, math.degrees(at), math.degrees(ab),
            [(t / 1e6, line) for t, line in zip(k.log_times, k.log, strict=True)])
    return r


@pytest.fixture(scope="module")
def faithful() -> Any:
    r = run_robot(FirmwareFixes(), commands=False)
    yield r
    r.robot.close()


@pytest.fixture(scope="module")
def fixed() -> Any:
    r = run_robot(FirmwareFixes(h2=True), commands=True)
    yield r
    r.robot.close()


# ---------------------------------------------------------------------- boot


BOOT_LINES = [  # serial-log.md "Default boot", lines 1-33: the lines of main.cpp, ConfigService,
    # WiFiService and the drivers (the other services' lines are checked where they are ported)
    "", "[BugBot] setup()", "[BugBot] wake cause=0, sleepSwitch=1 (RUN)",
    "[BugBot] I2C mutex recreated",
    "[CONFIG] Loading /config/wifi.cfg", "[CONFIG] Loading /config/motion.cfg",
    "[CONFIG] Loading /config/system.cfg", "[CONFIG] Loading /config/arena.cfg",
    "[CONFIG] wifi=1 motion=1 system=1 arena=1", "[CONFIG] ===== Active runtime config =====",
    "[CONFIG] wifi sta=0 ssid='' ap=1 ap_ssid='bugbot_setup' host=bugbot mdns=1 timeout=15000",
    "[CONFIG] motion field=1 lin=1.00 rot=1.00 ctrlHz=50 hold=1 slew=1",
    "[CONFIG] system bootDelay=300 logToSd=0 telemetry=5 ui=10",
    "[BugBot] usb init: 0", "[BugBot] USB present(raw): NO",  # the scenario has no USB host
    "[BugBot] Battery estimate: 3.95 V", "[BugBot] system power enabled=1",
    "[I2C scan] devices at: 0x29 0x40 0x68 0x70",
    "[WiFi] stop(): before mode=0 status=254", "[WiFi] stop(): after mode=0 status=254",
    "[WiFi] AP: SSID='bugbot_setup'", "[WiFi] AP up: 192.168.4.1",
    "[WiFi] TX task started (pose=5 Hz, lidar=5 Hz)",
    "[BugBot] mDNS ready: http://bugbot.local/config",
    "[BugBot] camera suspended on startup (thermal test)",
    "[BugBot] IP=192.168.4.1  UI: http://192.168.4.1/config",
    "[BugBot] mDNS UI: http://bugbot.local/config",
    "[LidarLib] resolution after set: 64 (8x8 OK)", "[LidarLib] begin ok \u2014 8x8 mode, 15 Hz",
    "[LidarLib] setRangingFrequency(30) rejected by sensor",
]
OTHER_SERVICES = ("[Pose]", "[Arena]", "[CameraAPI]", "[ArUco]", "[Cam]", "[TinyML]", "[MIDI]",
                  "[Calib]", "[WS] ")  # [WS] lines may come at any point after "AP up"


def test_boot_log_is_the_firmwares_with_virtual_timestamps(faithful: Run) -> None:
    r = faithful
    mine = [line for _, line in r.log if not line.startswith(OTHER_SERVICES)]
    assert mine[:len(BOOT_LINES)] == BOOT_LINES
    assert r.log[0][0] == 200.0  # the 200 ms Serial wait
    assert r.line_ms("[BugBot] I2C mutex recreated") == pytest.approx(207, abs=0.1)
    cfg = r.line_ms("[CONFIG] system bootDelay=")
    assert cfg - 207 == pytest.approx(6 + 46.4, abs=1)  # config load + arena.cfg's flash write
    usb = r.line_ms("[BugBot] usb init")
    assert usb - cfg == pytest.approx(300, abs=0.5)  # boot_delay_ms
    scan = r.line_ms("[I2C scan] devices at:")
    assert 5 < scan - usb < 30  # 112 probes under g_i2cMutex
    ap = r.line_ms("[WiFi] AP up: 192.168.4.1")
    assert ap - scan == pytest.approx(650, abs=1)  # stop 5 x 100, +100, AP mode +50
    done = r.line_ms("[BugBot] mDNS UI:")
    assert done - ap == pytest.approx(600, abs=15)  # the camera-suspend stall
    assert 1700 < done < 2100  # firmware-tasks.md: loop starts at ~2 s
    lidar = r.line_ms("[LidarLib] begin ok")
    assert 2.0 < (lidar - 300 - scan) / 1000 < 4.0  # bring-up at +300 ms, held ~3 s
    imu = r.line_ms("[BMI270] init OK addr=0x68 biasZ=")
    assert r.line_ms("[Odom] BMI270 init OK") == imu > lidar
    pwr = [(t, line) for t, line in r.log if line.startswith("[PWR] ")]
    assert [round(t / 1000) for t, _ in pwr] == [20]  # first at uptime > 20 s
    assert pwr[0][1] == "[PWR] usbRaw=0 usb=0 sleepRaw=1 enabled=1 ws=1 bat=3.95"


def test_task_creation_order_cores_priorities(faithful: Run) -> None:
    spec = [  # firmware-tasks.md section 1 (+ async_tcp, created by the server start)
        ("loopTask", 1, 1, 8192, "internal"),
        ("chime", 1, 1, 6144, "psram"),
        ("odom", 1, 3, 6144, "psram"),
        ("motion", 1, 3, 10240, "psram"),
        ("lidar", 1, 2, 16384, "psram"),
        ("async_tcp", 1, 10, 16384, "internal"),
        ("net_tx", 1, 2, 12288, "psram"),
        ("cam", 0, 1, 49152, "psram"),
    ]
    got = [(t.name, t.affinity, t.base_prio, t.stack_bytes, t.caps)
           for _, t in faithful.watch.created if t.name in {s[0] for s in spec}]
    assert got == spec
    times = {t.name: ns / 1e6 for ns, t in faithful.watch.created}
    scan = faithful.line_ms("[I2C scan]")
    assert times["odom"] == times["motion"] == times["lidar"] == pytest.approx(scan, abs=0.1)


def test_odom_every_5_ms(faithful: Run, fixed: Run) -> None:
    ready_f = faithful.line_ms("[Odom] BMI270 init OK")
    ready_h2 = fixed.line_ms("[Odom] BMI270 init OK")
    assert ready_h2 < 4000  # 500 ms + lidar-free init + ~1.55 s bias calibration
    p = [t / 1e6 for t in fixed.fw.odom.stats.publish_ns if t > 8e9]
    gaps = [b - a for a, b in zip(p, p[1:], strict=False)]
    assert statistics.median(gaps) == pytest.approx(5.0, abs=0.01) and max(gaps) < 12
    # faithful: vTaskDelayUntil keeps 200 Hz on average, in bursts between ToF frames
    pf = [t / 1e6 for t in faithful.fw.odom.stats.publish_ns if t > ready_f * 1e6 + 1e9]
    rate = (len(pf) - 1) / ((pf[-1] - pf[0]) / 1000)
    assert rate == pytest.approx(200, rel=0.03)


def test_tof_task_at_its_real_rate(faithful: Run) -> None:
    st = faithful.fw.lidar.stats
    fr = [t / 1e6 for t in st.frame_ns]
    rate = (len(fr) - 1) / ((fr[-1] - fr[0]) / 1000)
    assert rate == pytest.approx(15.0, abs=0.3)  # the sensor's 8x8 maximum, not the 30 Hz asked
    assert st.no_frame > 0  # the 33 ms period: data-ready polls time out in between
    assert faithful.fw.lidar.generation is not None and faithful.fw.lidar.gen_.peek() == st.frames


def test_motion_every_command_and_every_20_ms(fixed: Run) -> None:
    st = fixed.fw.motion.stats
    wakes = [t / 1e6 for t in st.wake_ns]
    for c in COMMANDS_MS:
        assert any(c <= w <= c + 1.0 for w in wakes), f"no motion pass after the {c} ms command"
    # idle: ulTaskNotifyTake(20 ms) after each ~3 ms PCA9685 write (so ~43 Hz, not 50 Hz)
    ends = [t / 1e6 for t in st.write_ns]
    waits = [w - max(e for e in ends if e <= w) for w in wakes if 8000 < w < 18000]
    assert len(waits) > 100
    assert all(19.0 <= x <= 20.5 for x in waits), sorted(waits)[-3:]


def test_telemetry_rate_and_decoding(faithful: Run) -> None:
    out = faithful.robot.net.sent_frames(HOST_CLIENT)
    poses = [(s.t_ns / 1e6, decode_outgoing(s.frame)) for s in out if isinstance(s.frame, bytes)]
    assert poses and all(isinstance(p, PosePacket) for _, p in poses)
    times = [t for t, _ in poses]
    gaps = [b - a for a, b in zip(times, times[1:], strict=False)]
    assert statistics.median(gaps) == pytest.approx(200, abs=1) and max(gaps) < 210  # 5 Hz
    assert [p.seq for _, p in poses] == list(range(len(poses)))
    texts = [(s.t_ns / 1e6, decode_outgoing(s.frame)) for s in out if isinstance(s.frame, str)]
    assert [round(t - times[0]) for t, _ in texts] == [9800, 19800]  # every 10 s of net_tx
    assert all(isinstance(b, BatteryText) and b.volts == pytest.approx(3.95, abs=0.01)
               for _, b in texts)
    last = poses[-1][1]
    yaw = math.degrees(faithful.fw.pose.peek().yaw_rad)
    assert (last.yaw_deg - yaw + 180) % 360 - 180 == pytest.approx(0, abs=10)


# ---------------------------------------------------------------------- H2


def test_h2_faithful_tof_task_holds_the_bus(faithful: Run) -> None:
    w = faithful.watch
    init = w.hold_ms("lidar")[0]
    assert init > 2000  # the VL53L5CX bring-up in one hold
    frames = w.hold_ms("lidar", after_ns=int(faithful.line_ms("[LidarLib] begin ok") * 1e6))
    assert statistics.median(frames) > 30 and max(frames) > 45  # tens of ms per frame
    assert w.failures("motion") >= 20  # motion's 50 ms waits lost (output skipped, H3)
    ready = faithful.line_ms("[Odom] BMI270 init OK")
    assert w.failures("odom", before_ns=int(ready * 1e6)) >= 10  # bias samples lost
    assert ready > 10_000  # the 300-sample bias calibration starved: ~1 sample per frame


def test_h2_faithful_gaps_drop_yaw(faithful: Run) -> None:
    gaps = [g for a, g in zip(faithful.fw.odom.stats.publish_ns,
                              faithful.fw.odom.stats.gaps_ms(), strict=False)
            if TURN_FROM_MS * 1e6 < a < TURN_TO_MS * 1e6]
    assert sum(g > 50 for g in gaps) >= 10
    assert faithful.true_turn_deg > 300
    err = (faithful.bus_turn_deg - faithful.true_turn_deg) / faithful.true_turn_deg
    assert err < -0.2  # the rotation during each > 50 ms gap is not integrated


def test_h2_fix_gaps_gone(fixed: Run) -> None:
    w = fixed.watch
    assert max(w.hold_ms("lidar")) < 5  # per-transaction locking, bring-up included
    ready = fixed.line_ms("[Odom] BMI270 init OK")
    assert w.failures("motion", after_ns=int(ready * 1e6)) == 0
    assert w.failures("odom", after_ns=int(ready * 1e6)) == 0
    gaps = [g for a, g in zip(fixed.fw.odom.stats.publish_ns, fixed.fw.odom.stats.gaps_ms(),
                              strict=False) if a > ready * 1e6]
    assert max(gaps) < 15
    err = (fixed.bus_turn_deg - fixed.true_turn_deg) / fixed.true_turn_deg
    assert abs(err) < 0.05
    assert fixed.fw.lidar.stats.frames > 250  # the ToF still runs at its 15 Hz


# ---------------------------------------------------------------------- H4, serial shell


def _host_dies(fixes: FirmwareFixes) -> Robot:
    """Drive, then the host disconnects (h2 on in both builds: the bus is not starved)."""
    sc = dataclasses.replace(default_scenario(), duration_ms=5600, timeline=(
        TimelineEntry(4500, VectorCommand(0.4, 0.0, 0.0)),))
    robot = build_robot(sc, fixes=fixes)
    robot.net.disconnect(HOST_CLIENT, at_ms=4700)
    robot.run(until_ms=4800)
    assert any(abs(d) > 0.3 for d in robot.motors.duties)  # driving when the host died
    robot.run(until_ms=5600)
    return robot


def test_h4_robot_drives_on_after_the_host_is_gone() -> None:
    robot = _host_dies(FirmwareFixes(h2=True))
    try:
        assert any(abs(d) > 0.3 for d in robot.motors.duties)
        assert robot.app.firmware.power.system_enabled()  # the command keeps the rail on too
    finally:
        robot.close()


def test_h4_fix_deadman_stops_within_teleop_timeout() -> None:
    robot = _host_dies(FirmwareFixes(h2=True, h4=True))
    try:
        assert robot.motors.duties == (0.0, 0.0, 0.0, 0.0)
        assert robot.app.firmware.motion.stats.deadman_stops == 1
    finally:
        robot.close()


def test_serial_shell_sets_and_saves() -> None:
    robot = build_robot(dataclasses.replace(default_scenario(), timeline=()))
    try:
        feed_serial(robot.kernel, "help\nteleop_timeout_ms=250\nbogus\n", at_ms=2500)
        robot.run(until_ms=2800)  # the save: four files, ~46 ms of flash stall each
        fw = robot.app.firmware
        log = robot.kernel.log
        at = log.index("[CFG] Commands:")
        assert log[at:at + 23] == list(HELP_LINES)
        at = log.index("[CONFIG] Saved all config files to LittleFS", at)
        assert log[at + 1:at + 3] == ["[CFG] OK: teleop_timeout_ms = 250  (saved)",
                                      "[CFG] Unknown command: bogus  (type 'help')"]
        assert fw.runtime_cfg.motion.teleop_timeout_ms == 250
        assert fw.motion.cfg_.cell("teleop_timeout_ms").peek() == 250
        text = (robot.fs_root / "config" / "motion.cfg").read_text()
        assert "teleop_timeout_ms=250" in text
    finally:
        robot.close()
