"""Named fix options for the firmware's known hazards (firmware-locking.md section 4).

Every option is False by default: the default build is the faithful port, hazards included.
A test turns one option on to show that the finding of the faithful build goes away. The table
`FIXES` says, as data, which hazard each option addresses and exactly what it changes; the
dataclass fields carry the same one-line text as ``metadata["doc"]`` for the command line.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field, fields
from typing import Any


@dataclass(frozen=True)
class FixInfo:
    """One fix option: the hazard it addresses, what goes wrong, and what the fix changes."""

    hazard: str
    problem: str
    change: str
    where: str


FIXES: dict[str, FixInfo] = {
    "h2": FixInfo(
        "H2",
        "the ToF task holds g_i2cMutex through a data-ready poll of up to 50 ms plus a ~40 ms "
        "result read (and ~3 s at bring-up), longer than motion's 50 ms and odom's 60 ms lock "
        "timeouts; odom gaps > 50 ms are then dropped from the yaw integral",
        "LidarService takes g_i2cMutex per I2C transaction (a locking Wire: data-ready polls and "
        "every 32-byte chunk of the result read lock and release separately, the 1 ms poll "
        "sleeps run unlocked; the bring-up too); the BMI270 gap guard integrates gaps up to "
        "0.5 s with the current rate instead of dropping them",
        "services/lidar_service.py, services/core/bus_locks.py (LockingWire), "
        "services/odom_service.py"),
    "h3": FixInfo(
        "H3",
        "on a 50 ms output-lock timeout motion skips the PCA9685 write (the old duty stays "
        "applied, even after Stop) although the slew state already advanced; the re-init flag "
        "is cleared before its 100 ms lock, so a failed lock loses the PCA9685 re-init",
        "on an output-lock timeout the slew state is rolled back to what was last written and "
        "the iteration is retried at once (no wait for the next period); the re-init flag is "
        "cleared only after the re-init ran under the lock",
        "services/motion_service.py"),
    "h4": FixInfo(
        "H4",
        "no command deadman in Wi-Fi mode: the teleop timeout only zeroes a command that is "
        "already zero, so a host that dies mid-drive leaves the robot driving",
        "motion zeroes a non-zero command when no setCommand/setCommandVec arrived for "
        "teleop_timeout_ms (0 keeps it disabled)",
        "services/motion_service.py"),
    "h5": FixInfo(
        "H5",
        "the command vector is three unprotected floats stored and loaded one by one from "
        "several tasks, so motion can act on a torn mix of two commands",
        "setCommandVec stores, and the motion task loads, the three floats as one struct "
        "inside a spinlock (MotionService cmdMux_)",
        "services/motion_service.py"),
    "h12": FixInfo(
        "H12",
        "BMI270 driver state (bias, filter, yaw integral, offset, the sample struct) is used "
        "by odom and by callers of recalibrate_bias/correct_yaw_rad in other tasks with no lock; "
        "so is OdomService's imuReady_ flag, set by odom and read by those callers as the gate",
        "OdomService serialises every driver call (read_yaw_deg, recalibrate_bias, "
        "correct_yaw_rad, the accessors) with a driver mutex, and sets and reads imuReady_ "
        "under it",
        "services/odom_service.py"),
    "h13": FixInfo(
        "H13",
        "odom publishes yaw as PoseBus get -> modify -> update in two critical sections, so a "
        "second pose writer between them has its x/y overwritten",
        "odom publishes with PoseBus.update_yaw: read-modify-write in one critical section; "
        "PoseService (seed profile), which replaces all three fields, publishes with no get, "
        "its PoseBus.update reading the pose inside its one section (get -> modify -> update "
        "merged), so neither writer writes back what it read in an earlier section",
        "services/core/pose_bus.py, services/odom_service.py, services/pose_service.py"),
    "h24": FixInfo(
        "H24",
        "protocol: clients classify robot->host binary messages by length (20 = pose, 44/76 = "
        "legacy LiDAR; software/web-ui by length alone), but the firmware's send helpers emit "
        "other packets of those lengths unpadded (a 5-byte snapshot is 20 bytes, a 3-cell map "
        "delta or a 1x11 map 44), which such a client misreads as a pose or a LiDAR scan "
        "(found by the port; not in firmware-locking.md)",
        "WebWS.send_binary appends one zero byte to any frame of 20, 44 or 76 bytes but the "
        "pose (clients accept the longer body)",
        "services/net/web_ws.py, services/net/ws_packets.py (pad_if_ambiguous)"),
    "h1": FixInfo(
        "H1",
        "a same-mode CameraService::setConsumer swaps the consumer pointer and runs the old "
        "consumer's onDeactivate (freeing the AprilTag detector) at once in the caller's task, "
        "while cam on core 0 may be inside that consumer's onFrame using it",
        "a same-mode switch first pauses the capture loop and waits until it reports idle "
        "(outside onFrame), swaps, runs deactivate/activate, then restores the pause request",
        "services/camera_service.py"),
    "h6": FixInfo(
        "H6",
        "WiFiService::startWithTelemetry replaces main.cpp's vector callback with one without "
        "the calibration check, so host vectors override calibration moves; and a cancel in "
        "async_tcp can preempt CalibService::tick after its phase read, which then acts on the "
        "stale phase (a move after the cancel)",
        "WiFiService's vector callback refuses vectors while calibration runs, as main.cpp's; "
        "trigger, cancel and tick serialise on a mutex",
        "services/wifi_service.py, services/calib_service.py"),
    "h7": FixInfo(
        "H7",
        "CameraService::resume never checks whether the camera already runs: a second "
        "{\"camera\":\"on\"} runs esp_camera_init on a live driver",
        "resume leaves a running camera alone (only the pause request is cleared)",
        "services/camera_service.py"),
    "h8": FixInfo(
        "H8",
        "AsyncWebSocket's client list is appended on connect (async_tcp), erased by "
        "cleanupClients (async_tcp on connect, loopTask and net_tx through WebWS::poll, whose "
        "5 s timer is one function-local static) and iterated by count/textAll/binaryAll "
        "(net_tx, cam, loopTask, async_tcp) with no lock; binary sends are serialised only "
        "with each other by sendMtx_ and text sends take no lock at all",
        "WebWS takes a client-list mutex around every use of the list: the connect's append "
        "and cleanup, poll (its timer too), count() and the textAll/binaryAll iterations (a "
        "binary send takes it inside sendMtx_, so the order is always sendMtx_ -> list)",
        "services/net/web_ws.py"),
    "h15": FixInfo(
        "H15",
        "WebWS's five std::function callbacks are assigned by loopTask in setup after the "
        "server already accepts clients (main.cpp:747-792, WiFiService.cpp:124-132), while "
        "async_tcp may be invoking them",
        "WebWS assigns each callback under a callback mutex, and async_tcp copies the callback "
        "under the same mutex before calling the copy",
        "services/net/web_ws.py"),
    "h14": FixInfo(
        "H14",
        "the config portal copies the running config, saves all four files and assigns the "
        "copy in async_tcp while the serial shell edits the same config in place and saves it "
        "in loopTask, with no lock: the two saves interleave file by file, so a portal change "
        "that answered 'saved' can be overwritten by the shell's older copy and is gone after "
        "the reboot",
        "the shell's config-writing commands and the portal's POST each run their whole edit "
        "and save under one config mutex (services/config/config_lock.py); the WebSocket "
        "motion toggles are not covered",
        "services/config/config_lock.py, services/diag_service.py, "
        "services/config/config_portal_service.py"),
    "h16": FixInfo(
        "H16",
        "ESP-NOW BLINK flashes the LED with six 120 ms sleeps inside loopTask "
        "(EspNowService.cpp:239-245): for ~720 ms the receive ring is not drained (8 slots, "
        "7 usable: later frames are dropped) and the 500 ms motion deadman and the lease are "
        "not checked, so a drive command outlives its sender by up to ~1.2 s",
        "the same flashes are stepped by EspNowService::tick from the elapsed time (no sleep), "
        "so the ring, the deadman and the lease keep running during a BLINK",
        "services/net/espnow_service.py"),
    "h21": FixInfo(
        "H21",
        "WiFiLib's udp_tx sends its UDP packets while holding a critical section "
        "(WiFiLib.cpp:187-194): each sendto runs with interrupts masked and the other core "
        "spinning on the mux (reachable only in the seed-udp profile)",
        "the packets are built and the destination copied inside the section; they are sent "
        "after it",
        "services/wifi_lib.py"),
    "h17": FixInfo(
        "H17",
        "ActuatorService's state and hardware (servo angles, buzzer frequency, LED RGB and the "
        "pixel buffer, the WS LED gate, the LED lock time, last use) are written by loopTask "
        "(battery pulse, MIDI), async_tcp (WebSocket text) and the chime task with no lock, so "
        "a remembered colour or tone can be a mix of two writers' (ActuatorService.cpp:99-117)",
        "every ActuatorService operation runs under one recursive actuator mutex (the chime's "
        "closing buzzer-off still ends a MIDI note: that is ordering, not a data race)",
        "services/actuator_service.py, services/main.py"),
    "h25": FixInfo(
        "H25",
        "an actuator setter switches the rail on itself (ActuatorService.cpp:67-73) without "
        "asking motion to re-initialise the PCA9685; loop's gating then finds the rail on and "
        "does not re-init either, so the PCA9685 stays in its power-on sleep and the motors do "
        "not answer until the next power cycle: after the rail idled off, a WebSocket connect's "
        "CONNECTED chime (or a servo/buzzer command) that runs before loop's gating leaves the "
        "robot undrivable (found by the port, from svc-vision.md 9.2 and svc-motion-odom.md "
        "2.6; not in firmware-locking.md, a consequence of H18's unlocked rail)",
        "ActuatorService calls MotionService::signalPowerRestored after it switched the rail "
        "on, as loop's gating does",
        "services/actuator_service.py, services/main.py"),
    "h19": FixInfo(
        "H19",
        "control_rate_hz above 1000 makes motion's wait 1000/N = 0 ms, i.e. 0 ticks "
        "(MotionService.cpp:114, :127): the priority-3 motion task then blocks only inside bus "
        "waits and starves lidar, net_tx, loopTask and the chime on core 1; nothing validates "
        "the value",
        "a wait of 0 ticks becomes 1 tick (motion runs at most at the 1 kHz tick rate and "
        "yields the core between passes)",
        "services/motion_service.py"),
    "h23": FixInfo(
        "H23",
        "loop's safety timeouts (calibration move ends, the MIDI motion timeout, the ESP-NOW "
        "deadman) are evaluated only when loop runs, and the serial shell's camera_on / "
        "camera_off run inside loop (camera init ~120 ms; a suspend waits up to 5 s for the "
        "camera task to go idle): a calibration move keeps driving for that much longer",
        "the shell hands camera_on / camera_off to a one-shot task (cam_ctl, priority 1, core "
        "1, loopTask's peer) and returns, so loop keeps ticking while the camera call blocks",
        "services/diag_service.py"),
    "h7s": FixInfo(
        "H7",
        "camera control (setConsumer/suspend/resume) runs in three tasks with no mutual "
        "exclusion, and the pause/idle handshake is volatile flags with no ordering: what cam "
        "did before raising idle (the driver's frame, onFrame's buffers) is not ordered before "
        "the caller's deinit or consumer swap, what the caller set up before clearing the pause "
        "is not ordered before cam's next frame, and a sticky idle from an earlier pause can "
        "be taken for the new one",
        "CameraService's control calls take a control mutex; sleepRequested_, idle_ and "
        "inited_ are std::atomic (seq_cst); a call that pauses the task first clears idle_",
        "services/camera_service.py (OrderedCameraService)"),
    "h18": FixInfo(
        "H18",
        "the rail flag and GPIO43 are switched without a lock by loop's auto power gating and "
        "by the command and actuator setters of other tasks (BoardPowerLib.h:30-38, "
        "MotionService.cpp:62-65, ActuatorService.cpp:67-73): loop decides \"not wanted\", a "
        "setter finds the rail on (or switches it on and, an actuator, sleeps the 12 ms settle "
        "before it marks its use), and loop then switches it off under the fresh command or "
        "cue; the PCA9685 loses its registers and the drive waits for a re-init (a cue after "
        "the rail idled off: off for ~10 ms of its settle on every such cue)",
        "BoardPowerLib switches and reads the rail inside a critical section; a setter claims "
        "the rail (count the claim, switch on if off, in one section; an actuator marks its "
        "use first) and loop reads the claim count before deciding and switches off only if "
        "no claim came since (a power mutex around loop's decision would nest the actuator "
        "mutex of h17 in the opposite order to the setters'); an actuator's switch-on still "
        "leaves the PCA9685 asleep without h25 (the faithful off/on flap re-inited it by "
        "accident)",
        "services/board_power_lib.py, services/main.py, services/motion_service.py, "
        "services/actuator_service.py"),
    "h20": FixInfo(
        "H20",
        "the minimal sleep boot's check is the debouncer's first call, never stable, so a "
        "switch at SLEEP reboots the chip every ~0.3 s for ever with the PCA9685 still "
        "driving the motors (main.cpp:171-184, :305-309); loop's idle gyro recalibration keys "
        "on motion's sleep-quiesced flag, so it never runs (main.cpp:1187); the motion and "
        "lidar sleep branches report idle even when their stop timed out on the bus "
        "(MotionService.cpp:130-134, LidarService.cpp:44-50)",
        "the minimal boot seeds the debouncer and asks it every 5 ms until the SLEEP level was "
        "held 80 ms (RUN: abort as before), then runs its sleep entry (I2C, actuators off, "
        "BMI270 and PCA9685 sleep, rail off, I2C released, deep sleep); loop recalibrates the "
        "gyro once per idle period when no non-zero command is stored and none was set for "
        "3 s (in loopTask while odom runs: H12, use with h12; it blocks loop ~1.1 s with "
        "h12, seconds without: loopTask's reads lose g_i2cMutex to lidar and odom and time "
        "out); the sleep branches report idle, and lidar its ranging stopped, only once the "
        "stop ran under the bus lock",
        "services/main.py, services/motion_service.py, services/lidar_service.py"),
    "h22": FixInfo(
        "H22",
        "async_tcp (priority 10, core 1) runs the portal's handlers and the WebSocket camera "
        "commands to the end: a handler that computes (the ~16 KB /config page; 0.7 ms "
        "modelled, 100 ms injected) keeps odom, motion and a lidar task that holds g_i2cMutex "
        "off the core (inheritance lifts lidar only to 3), so odom's 60 ms bus wait times out "
        "and odom and motion pause ~100 ms; a camera on/off waits in async_tcp (init ~170 ms, "
        "idle waits up to 5 s) and holds back the WebSocket commands behind it; and cam "
        "(priority 1, core 0), preempted on core 0 while it holds sendMtx_ for a tag send, "
        "makes net_tx's 20 ms take time out and the pose is dropped silently (WebWS.cpp:"
        "165-168). Flash-write stalls (H22c) are the chip's: no option",
        "the portal's handler work (page, JSON, the POST's edit and save) runs in a one-shot "
        "portal_job task (priority 1, core 1) while async_tcp waits for it blocked, then "
        "answers; the WebSocket's camera commands are queued to a ws_cam_ctl task (priority "
        "1, core 1) that runs them in order; net_tx keeps a pose whose sendMtx_ take timed "
        "out due and sends it on its next 5 ms pass (same seq)",
        "services/config/config_portal_service.py, services/camera_service.py "
        "(CameraControlTask), services/main.py (on_ws_text), services/wifi_service.py, "
        "services/net/web_ws.py (send_pose_status)"),
}
"""The fix options as data: name -> hazard, problem, change, files."""


def _opt(name: str) -> Any:
    info = FIXES[name]
    return field(default=False, metadata={"doc": f"{info.hazard}: {info.change}",
                                          "hazard": info.hazard})


@dataclass(frozen=True)
class FirmwareFixes:
    """Which hazard fixes are on; all False (the default) is the faithful firmware."""

    h2: bool = _opt("h2")
    h3: bool = _opt("h3")
    h4: bool = _opt("h4")
    h5: bool = _opt("h5")
    h12: bool = _opt("h12")
    h13: bool = _opt("h13")
    h1: bool = _opt("h1")
    h6: bool = _opt("h6")
    h7: bool = _opt("h7")
    h24: bool = _opt("h24")
    h17: bool = _opt("h17")
    h25: bool = _opt("h25")
    h8: bool = _opt("h8")
    h15: bool = _opt("h15")
    h7s: bool = _opt("h7s")
    h14: bool = _opt("h14")
    h16: bool = _opt("h16")
    h21: bool = _opt("h21")
    h19: bool = _opt("h19")
    h23: bool = _opt("h23")
    h18: bool = _opt("h18")
    h20: bool = _opt("h20")
    h22: bool = _opt("h22")

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """All option names, in declaration order."""
        return tuple(f.name for f in fields(cls))

    @classmethod
    def of(cls, names: Iterable[str]) -> FirmwareFixes:
        """The options named in ``names`` on ("all" turns every option on)."""
        on: dict[str, bool] = {}
        for n in names:
            if n == "all":
                on.update(dict.fromkeys(cls.names(), True))
            elif n not in FIXES:
                raise ValueError(f"unknown fix option {n!r}; known: {', '.join(cls.names())}")
            else:
                on[n] = True
        return cls(**on)

    @classmethod
    def all(cls) -> FirmwareFixes:
        """Every fix on."""
        return cls.of(["all"])

    def enabled(self) -> tuple[str, ...]:
        """The names of the options that are on."""
        return tuple(n for n in self.names() if getattr(self, n))

    @property
    def faithful(self) -> bool:
        """True when no fix is on."""
        return not self.enabled()


FAITHFUL = FirmwareFixes()
"""The default build: every fix off."""
