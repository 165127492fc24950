"""main.cpp: the firmware entry, setup() and loop(), wiring the services as the robot does.

firmware-tasks.md sections 4 and 6. `make_app(fixes, fs_root)` gives the ``app_main`` that
arduino-esp32 runs: ``loopTask`` (core 1, priority 1) runs `setup()` once, then `loop()` for
ever. The static singletons of main.cpp:71-95 are built at each boot (an ``esp_restart`` gives
fresh ones); the LittleFS partition (``fs_root``) persists. Hardware is reached only through
Wire, the GPIO/ADC pins and ``emu.net``.

Not ported (out of this part's scope) and replaced by stubs or skipped, each noted where it
happens: CameraService (a stub `cam` task keeps the boot-time suspend
handshake), the camera HTTP server, CV services, CalibService, mDNS, ScriptService,
and the sleep paths (firmware-tasks.md section 7). The ESP-NOW mode
(services/net/espnow_service.py), the config portal (services/config/config_portal_service.py),
DiagService (the serial shell, services/diag_service.py), SDCardDriver and the seed-udp
profile's WiFiLib/WiFiGlue are ported. ActuatorService, DroidChime,
the USB battery pulse and MidiService are ported (services/actuator_service.py,
droid_chime.py, battery_led.py, midi_service.py).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from emu.arduino import (
    HIGH,
    INPUT_PULLUP,
    LOW,
    OUTPUT_OPEN_DRAIN,
    Serial,
    Wire,
    arduino_main,
    delay,
    delayMicroseconds,
    digitalRead,
    digitalWrite,
    millis,
    pinMode,
)
from emu.freertos import (
    esp_restart,
    portMAX_DELAY,
    vTaskDelay,
)
from emu.kernel import current_kernel
from emu.shared import Shared
from services.actuator_service import ActuatorService
from services.apriltag_service import AprilTagService
from services.battery_led import BatteryLed
from services.board_power_lib import BoardPowerLib
from services.calib_service import CalibService
from services.camera_api import CameraAPI
from services.camera_service import CameraService
from services.config.app_config import AppConfig
from services.config.config_lock import ConfigLock
from services.config.config_portal_service import ConfigPortalService
from services.config.config_service import ConfigService
from services.config.littlefs import FsFault, FsFaults, LittleFS
from services.config.robot_config import LOOP_TIMINGS, PCA9685, ROBOT_CONFIG, SYSTEM
from services.core.bus_locks import I2C_LOCK, I2C_UNLOCK, create_i2c_mutex, delete_i2c_mutex
from services.core.pose_bus import PoseBus
from services.costs import cost
from services.cv_consumers import make_consumer
from services.diag_service import DiagService
from services.drivers.sd_card_driver import SDCardDriver
from services.droid_chime import (
    CHIME_CALIB_START,
    CHIME_CONNECTED,
    CHIME_DISCONNECTED,
    CHIME_LOW_BATTERY,
    CHIME_STARTUP,
    DroidChime,
)
from services.fixes import FAITHFUL, FirmwareFixes
from services.lidar_projector import LidarProjector
from services.lidar_service import LidarService
from services.midi_service import MidiService
from services.motion_service import NONZERO_POWER, MotionService
from services.net.espnow_service import EspNowService
from services.net.web_ws import WebWS
from services.net.ws_codec import (
    TextCalibrate,
    TextCamera,
    TextCmdIgnored,
    TextCommand,
    TextSettings,
)
from services.occupancy_map import OccupancyMap
from services.odom_service import OdomService
from services.pose_service import PoseService
from services.profiles import PROFILES, FirmwareProfile, profile_of
from services.scan_telemetry import ScanTelemetry
from services.util.c_printf import serial_printf
from services.wifi_glue import WiFiGlue
from services.wifi_lib import WiFiLib
from services.wifi_service import WiFiService

PINS = ROBOT_CONFIG.pins
SERIAL_WAIT_MS = 200
SLEEP_SWITCH_SETTLE_MS = 5
RECOVERY_HALF_PERIOD_US = 5
RECOVERY_MAX_CLOCKS = 9
WIRE_RESTART_MS = 2
SCAN_FIRST, SCAN_LAST = 0x08, 0x77
SCAN_LOCK_MS = 500
DEEP_SLEEP_RAIL_OFF_MS = 20
SLEEP_RESTART_MS = 20
WAKE_CAUSE_UNDEFINED = 0  # esp_sleep_wakeup_cause_t: power-on or reset (no deep-sleep wake)
LOOP_DELAY_TICKS = 2
LOW_BATTERY_MIN_V = 0.5
GYRO_RECAL_IDLE_MS = 3000
PCA_SLEEP_LOCK_MS = 300  # main.cpp:206-222 (fix h20's sleep entry)
PCA_MODE1 = 0x00
PCA_MODE1_SLEEP = 0x10
STOP_I2C_LOCK_MS = 200  # main.cpp:107-117
TAG_SIZE_MM = 37.5  # main.cpp:796 passes 37.5, not arena.cfg's tag_size_mm
CAMERA_FOV_H_DEG = 66.0
CAMERA_PORT = 81

# ---------------------------------------------------------------------- the firmware


class Firmware:
    """main.cpp's static objects and its setup()/loop() bodies."""

    # slots: many attributes; see emu.kernel.Kernel.__slots__ (CPython's fast attribute paths)
    __slots__ = (
        "actuators", "apriltag", "battery_led", "calib", "camera", "camera_api", "cfg_loaded",
        "cfg_svc", "chime", "cv_inert", "deb_raw",
        "deb_since_ms", "espnow_mode", "fixes", "fs", "i2c_devices", "last_low_batt_ms",
        "last_power_log_ms", "lidar", "loop_count", "midi", "motion", "net_ok", "occ_map", "odom",
        "pose", "pose_svc", "power", "profile", "projector", "recovery_clocks", "runtime_cfg",
        "setup_done_ms", "shell",
        "sleep_entry_in_progress", "usb_state", "wifi", "ws",
        "__dict__", "__weakref__",
    )

    def __init__(self, fixes: FirmwareFixes, fs: LittleFS,
                 profile: FirmwareProfile = PROFILES["shipped"]) -> None:
        self.fixes = fixes
        self.profile = profile
        self.fs = fs
        self.runtime_cfg = AppConfig()
        self.cfg_loaded = False
        self.cfg_svc = ConfigService(fs, log=Serial.println)
        self.pose = PoseBus()
        self.odom = OdomService(fixes)
        self.motion = MotionService(fixes)
        self.lidar = LidarService(fixes)
        # seed profile: the services main.cpp never constructs (svc-lidar-pose.md section 0)
        self.pose_svc = PoseService(fixes) if profile.pose_service else None
        self.projector = LidarProjector(self.lidar, self.pose) if profile.lidar_projector \
            else None
        self.occ_map = OccupancyMap() if profile.occupancy_map else None
        self.power = BoardPowerLib(h18=fixes.h18)
        self.ws = WebWS(pad_ambiguous=fixes.h24, lock_clients=fixes.h8,
                        lock_callbacks=fixes.h15)
        self.wifi = WiFiService(fixes)
        self.wifi_glue = WiFiGlue(WiFiLib(fixes), self.pose, self.projector, self.lidar) \
            if profile.legacy_udp else None
        self.actuators = ActuatorService(h17=fixes.h17, h18=fixes.h18)
        self.chime = DroidChime()
        self.midi = MidiService()
        self.battery_led = BatteryLed()
        self.camera = CameraService(fixes)
        self.camera_api = CameraAPI(self.camera)
        self.apriltag = AprilTagService()
        self.cv_inert: dict[str, Any] = {}  # the other CV consumers, made when first selected
        self.calib = CalibService(fixes)
        self.espnow = EspNowService(fixes)
        self.portal = ConfigPortalService(self)
        self.cfg_lock = ConfigLock(fixes.h14)  # fix h14 only: the firmware has no such lock
        self.sd = SDCardDriver()
        self.sleep_entry_in_progress: Shared[bool] = Shared("g_sleepEntryInProgress", False)
        self.net_ok = False
        self.espnow_mode = False
        self.i2c_devices: list[int] = []
        self.recovery_clocks = 0
        self.diag = DiagService(self)
        self.last_power_log_ms = 0
        self.last_low_batt_ms = 0
        self.usb_state: bool | None = None
        self.deb_raw: int | None = None
        self.deb_since_ms = 0
        self.minimal_boot = False
        self.recal_for_cmd_ms: int | None = None  # fix h20: the idle period last recalibrated
        self.setup_done_ms: int | None = None
        self.loop_count = 0

    # ---- setup (main.cpp:563-838) ---------------------------------------------------------
    def setup(self) -> None:
        """The boot sequence of firmware-tasks.md section 4, with serial-log.md's lines."""
        Serial.begin(SYSTEM.serial_baud)
        delay(SERIAL_WAIT_MS)
        rtc = current_kernel().hw.setdefault("rtc_slow_mem", {})  # survives esp_restart
        if rtc.pop("boot_to_sleep", False):
            self.minimal_sleep_boot()
            return
        Serial.println("\n[BugBot] setup()")
        pinMode(PINS.sleep_toggle, INPUT_PULLUP)
        delay(SLEEP_SWITCH_SETTLE_MS)
        raw = digitalRead(PINS.sleep_toggle)
        serial_printf("[BugBot] wake cause=%d, sleepSwitch=%d (%s)\n", WAKE_CAUSE_UNDEFINED,
                      raw, "RUN" if raw == HIGH else "SLEEP")
        self.start_i2c()
        self.load_config()
        cfg = self.runtime_cfg
        if self.profile.sd_card and cfg.system.log_to_sd:
            self.sd.begin()  # seed profiles: the optional SD card (main.cpp never mounts it)
        delay(cfg.system.boot_delay_ms)
        self.power.begin()
        if digitalRead(PINS.sleep_toggle) == LOW:
            Serial.println("[BugBot] Switch is in SLEEP position at boot")
            Serial.println("[BugBot] Entering deep sleep immediately")
            self.deep_sleep()
            return
        # step 9: actuators (auto-power copied at boot), WS LED writes on, the chime task
        s = cfg.system
        self.actuators.configure_auto_power(
            s.auto_peripheral_power, s.peripheral_idle_timeout_ms,
            s.peripheral_power_on_settle_ms, self.power,
            self.motion.signal_power_restored if self.fixes.h25 else None)  # fix h25
        self.actuators.begin()
        self.actuators.set_ws_led_enabled(True)
        self.chime.begin(self.actuators)
        self.usb_log()  # the first USB-state check prints "usb init"
        self.update_battery_led(millis())
        serial_printf("[BugBot] USB present(raw): %s\n",
                      "YES" if self.power.usb_present() else "NO")
        serial_printf("[BugBot] Battery estimate: %.2f V\n", self.power.battery_volts())
        self.debounced_sleep(millis())  # step 10: the first call is never "stable"
        self.power.set_system_enabled(True)
        serial_printf("[BugBot] system power enabled=%d\n", int(self.power.system_enabled()))
        self.i2c_scan()
        rc = ROBOT_CONFIG
        self.odom.start(self.pose, rc.odom_hz)
        s = cfg.system
        self.motion.configure_auto_power(s.auto_peripheral_power, s.peripheral_idle_timeout_ms,
                                         s.peripheral_power_on_settle_ms)
        self.motion.start(self.pose, self.power)
        self.lidar.start(rc.lidar_row, rc.lidar_hz)
        if self.pose_svc is not None:
            a = cfg.arena
            self.pose_svc.apply_arena_layout(a.width_mm, a.height_mm, a.tag_center_from_corner_mm)
            self.pose_svc.begin(self.pose, self.motion, None, self.lidar, self.odom)
        if s.espnow_enabled:
            self.setup_espnow()
            self.setup_done_ms = millis()
            return
        self.setup_wifi()
        self.setup_done_ms = millis()

    def setup_espnow(self) -> None:
        """The ESP-NOW branch of setup (main.cpp:653-687): no IP services at all.

        ScriptService and its shims, and TinyML/Blob/Contour/Face, are not ported (absent)."""
        self.espnow_mode = True
        Serial.println("[BugBot] ESP-NOW mode: WiFi/AP/WS/HTTP/mDNS/MIDI/UDP all DISABLED")
        s = self.runtime_cfg.system
        self.espnow.wire(self.motion, self.lidar, self.pose, self.power,
                         getattr(self, "actuators", None), self.sleep_entry_in_progress.get)
        if not self.espnow.begin(s.device_id, s.pairing_key, s.espnow_channel):
            Serial.println("[BugBot] ESP-NOW bring-up FAILED")
        self.apriltag.begin(self.ws, TAG_SIZE_MM, CAMERA_FOV_H_DEG)
        if self.camera.start():
            self.camera.set_consumer(self.apriltag)  # not suspended: detects from ~0.6 s
        else:
            Serial.println("[BugBot] Camera service failed to start (ESP-NOW mode)")
        self.apriltag.set_callback(self.on_tags_espnow)
        self.chime.play(CHIME_STARTUP)

    def on_tags_espnow(self, n: int, hits: list[Any]) -> None:
        """ESP-NOW mode's tag callback (main.cpp:680-683): per-tag chirps (no script cache)."""
        for h in hits[:n]:
            self.chime.notify_tag_id(h.id)

    def minimal_sleep_boot(self) -> None:
        """The boot after a sleep request (main.cpp:300-337): it always aborts (H20); fix h20
        debounces for real and goes on to the sleep entry."""
        Serial.println("\n[BugBot] minimal-sleep boot")
        Serial.println("[BugBot] minimal sleep-entry boot")
        pinMode(PINS.sleep_toggle, INPUT_PULLUP)
        if self.fixes.h20:
            stable = self.sleep_level_held()
        else:
            stable = self.debounced_sleep(millis())  # the first call is never stable [H20]
        if not stable:
            Serial.println("[BugBot] sleep toggle not stable LOW on minimal boot, aborting")
            self.minimal_boot = True
            self.power.begin()
            return
        self.minimal_sleep_entry()

    def sleep_level_held(self) -> bool:
        """Fix h20: the minimal boot's check: seed the debouncer, then ask it every 5 ms until
        the SLEEP level has been held for the debounce time (stable) or the pin reads RUN."""
        self.debounced_sleep(millis())  # seeds the level and its time
        while self.deb_raw == LOW:
            delay(SLEEP_SWITCH_SETTLE_MS)
            if self.debounced_sleep(millis()):
                return True
        return False

    def minimal_sleep_entry(self) -> None:
        """Fix h20 only (unreachable in the firmware): the minimal boot's sleep entry after its
        switch check (main.cpp:310-337; firmware-tasks.md section 7): I2C, actuators off,
        BMI270 and PCA9685 to sleep, rail off, I2C released, deep sleep. Floating the pins
        and arming the GPIO2 wake are not emulated (nothing observes them)."""
        self.start_i2c()
        self.actuators.all_off()
        Serial.println("[BugBot] actuators off")
        serial_printf("[BugBot] BMI270 sleep %s\n",
                      "OK" if self.odom.prepare_for_sleep() else "FAILED")
        self.pca9685_sleep()
        self.power.set_system_enabled(False)
        serial_printf("[BugBot] system power enabled=%d\n", int(self.power.system_enabled()))
        serial_printf("[BugBot] deep sleep wake on GPIO%d HIGH\n", PINS.sleep_toggle)
        Serial.println("[BugBot] Flip switch back to RUN to wake.")
        self.stop_i2c()
        while True:  # deep sleep: nothing runs until a wake reset (not emulated)
            vTaskDelay(portMAX_DELAY)

    def pca9685_sleep(self) -> None:
        """main.cpp:201-225 (sleep entry): under a 300 ms lock, MODE1 |= SLEEP (read, write)."""
        if not I2C_LOCK(PCA_SLEEP_LOCK_MS):
            Serial.println("[BugBot] PCA9685 sleep lock timeout")
            return
        addr = PCA9685.address
        Wire.beginTransmission(addr)
        Wire.write(PCA_MODE1)
        ok = Wire.endTransmission(False) == 0 and Wire.requestFrom(addr, 1) == 1
        if ok:
            mode1 = Wire.read()
            Wire.beginTransmission(addr)
            Wire.write(PCA_MODE1)
            Wire.write(mode1 | PCA_MODE1_SLEEP)
            ok = Wire.endTransmission() == 0
        I2C_UNLOCK()
        serial_printf("[BugBot] PCA9685 sleep %s\n", "OK" if ok else "FAILED")

    def stop_i2c(self) -> None:
        """stopI2C_ (main.cpp:107-117): under a 200 ms lock end the bus, then delete the mutex."""
        if not I2C_LOCK(STOP_I2C_LOCK_MS):
            Serial.println("[BugBot] I2C shutdown skipped (lock timeout)")
            return
        Wire.end()
        I2C_UNLOCK()
        delete_i2c_mutex()
        Serial.println("[BugBot] I2C shutdown complete")

    def start_i2c(self) -> None:
        """Bus recovery clocking, STOP, Wire end/2 ms/begin, 400 kHz, 100 ms, new g_i2cMutex."""
        sda, scl = PINS.i2c_sda, PINS.i2c_scl
        half = RECOVERY_HALF_PERIOD_US
        pinMode(sda, OUTPUT_OPEN_DRAIN)
        pinMode(scl, OUTPUT_OPEN_DRAIN)
        digitalWrite(sda, HIGH)
        digitalWrite(scl, HIGH)
        delayMicroseconds(half)
        clocks = 0
        while digitalRead(sda) == LOW and clocks < RECOVERY_MAX_CLOCKS:
            digitalWrite(scl, LOW)
            delayMicroseconds(half)
            digitalWrite(scl, HIGH)
            delayMicroseconds(half)
            clocks += 1
        digitalWrite(scl, LOW)  # STOP: SDA rises while SCL is high
        delayMicroseconds(half)
        digitalWrite(sda, LOW)
        delayMicroseconds(half)
        digitalWrite(scl, HIGH)
        delayMicroseconds(half)
        digitalWrite(sda, HIGH)
        delayMicroseconds(half)
        self.recovery_clocks = clocks
        Wire.end()
        delay(WIRE_RESTART_MS)
        Wire.begin(sda, scl)
        Wire.setClock(ROBOT_CONFIG.i2c_hz)
        Wire.setTimeOut(ROBOT_CONFIG.i2c_timeoutms)
        if create_i2c_mutex() is None:
            Serial.println("[BugBot] WARNING: failed to recreate I2C mutex")
        else:
            Serial.println("[BugBot] I2C mutex recreated")

    def load_config(self) -> None:
        """Defaults, mount, write missing files, parse the four files, push motion, print."""
        cost("setup.config_load")
        self.runtime_cfg, self.cfg_loaded = self.cfg_svc.boot_load()
        cfg = self.runtime_cfg
        self.motion.configure(cfg.motion)
        if not self.cfg_loaded and not cfg.system.safe_boot_on_config_error:
            Serial.println("[CONFIG] Config load failed and safe-boot disabled")
        w, m, s = cfg.wifi, cfg.motion, cfg.system
        Serial.println("[CONFIG] ===== Active runtime config =====")
        serial_printf("[CONFIG] wifi sta=%d ssid='%s' ap=%d ap_ssid='%s' host=%s mdns=%d "
                      "timeout=%lu\n", w.sta_enabled, w.sta_ssid, w.ap_enabled, w.ap_ssid,
                      w.hostname, w.mdns_enabled, w.connect_timeout_ms)
        serial_printf("[CONFIG] motion field=%d lin=%.2f rot=%.2f ctrlHz=%lu hold=%d slew=%d\n",
                      m.field_centric, m.max_linear_speed, m.max_rot_speed, m.control_rate_hz,
                      m.heading_hold_enabled, m.slew_limit_enabled)
        serial_printf("[CONFIG] system bootDelay=%lu logToSd=%d telemetry=%lu ui=%lu\n",
                      s.boot_delay_ms, s.log_to_sd, s.telemetry_rate_hz, s.ui_update_rate_hz)

    def i2c_scan(self) -> None:
        """Probe 0x08..0x77 under g_i2cMutex (500 ms); one line of the addresses that ACK."""
        found: list[int] = []
        if I2C_LOCK(SCAN_LOCK_MS):
            Serial.print("[I2C scan] devices at:")
            for addr in range(SCAN_FIRST, SCAN_LAST + 1):
                Wire.beginTransmission(addr)
                if Wire.endTransmission() == 0:
                    found.append(addr)
                    serial_printf(" 0x%02X", addr)
            Serial.println()
            I2C_UNLOCK()
        self.i2c_devices = found

    def deep_sleep(self) -> None:
        """Switch at SLEEP on power-up: arm wake on GPIO2 high, rail off, 20 ms, deep sleep."""
        self.power.set_system_enabled(False)
        delay(DEEP_SLEEP_RAIL_OFF_MS)
        while True:  # deep sleep: nothing runs until a wake reset (not emulated)
            vTaskDelay(portMAX_DELAY)

    def setup_wifi(self) -> None:
        """The Wi-Fi branch of setup (main.cpp:690-837)."""
        cfg = self.runtime_cfg
        w = cfg.wifi
        # 1: the config portal's routes (the static files: robot/http_routes.py)
        self.portal.attach(self.ws)
        self.wifi.configure(w.sta_enabled, w.ap_enabled, w.sta_ssid, w.sta_password,
                            w.wifi_sleep, w.ap_ssid, w.ap_password, w.connect_timeout_ms)
        self.wifi.set_hostname(w.hostname)
        motion = self.motion
        sleeping = self.sleep_entry_in_progress.get

        def on_control(d: int, speed: float) -> None:
            if not sleeping():
                motion.set_command(d, speed)

        def on_vector(lon: float, lat: float, rot: float) -> None:
            if not sleeping() and not self.calibration_running():
                motion.set_command_vec(lon, lat, rot)

        self.ws.on_control(on_control)
        self.ws.on_motion_vec(on_vector)
        self.wifi.sleep_guard = sleeping
        if self.fixes.h6:  # fix h6: WiFiService's vector callback keeps the calibration guard
            self.wifi.calib_guard = self.calibration_running
        s = cfg.system
        if self.projector is not None:
            self.wifi.scan_telemetry = ScanTelemetry(self.projector, self.occ_map, self.pose)
        if s.udp_messages_enabled:
            ok = self.wifi.start_with_telemetry(self.ws, self.pose, self.lidar, motion,
                                                self.power, s.telemetry_rate_hz,
                                                s.telemetry_rate_hz)
        else:
            ok = self.wifi.start(self.ws)
        self.net_ok = ok
        if ok and self.wifi_glue is not None and s.udp_messages_enabled:
            self.wifi_glue.begin(ROBOT_CONFIG.udp_hz)  # seed-udp: WiFiLib's UDP tasks
        mdns_up = False
        if not ok:
            Serial.println("[BugBot] Network bring-up FAILED")
        else:
            if not s.midi_enabled:
                Serial.println("[MIDI] disabled by config")
            else:
                self.midi.begin(self.motion, self.actuators)
            if w.mdns_enabled:
                mdns_up = True  # mDNS is not emulated: MDNS.begin succeeds
                serial_printf("[BugBot] mDNS ready: http://%s.local/config\n", w.hostname)
        self.ws.on_connect(lambda: self.chime.play(CHIME_CONNECTED))
        self.ws.on_disconnect(lambda: self.chime.play(CHIME_DISCONNECTED))
        self.ws.on_text(self.on_ws_text)
        # 7: AprilTag (tag 37.5 mm, FOV 66 deg: main.cpp:796); Blob and Contour process their
        # frames, TinyML and FaceDetect are inert without models (services/cv_consumers.py)
        self.apriltag.begin(self.ws, TAG_SIZE_MM, CAMERA_FOV_H_DEG)
        # 8: the capture task; the port-81 server even if it failed; AprilTag as the consumer
        # (same mode: a pointer swap); the boot-time suspend (waits ~0.6 s for the task)
        started = self.camera.start()
        if not started:
            Serial.println("[BugBot] Camera service failed to start")
        self.camera_api.begin(CAMERA_PORT)
        if started:
            self.camera.set_consumer(self.apriltag)
            self.camera.suspend()
            Serial.println("[BugBot] camera suspended on startup (thermal test)")
        # 9: calibration and the tag callback
        self.calib.begin(self.motion, self.pose, self.ws, self.fs)
        self.calib.load_from_flash()
        self.apriltag.set_callback(self.on_tags)
        if ok:
            ip = self.wifi.ip()
            serial_printf("[BugBot] IP=%s  UI: http://%s/config\n", ip, ip)
            if mdns_up:
                serial_printf("[BugBot] mDNS UI: http://%s.local/config\n", w.hostname)
        self.chime.play(CHIME_STARTUP)

    def calibration_running(self) -> bool:
        """CalibService::isRunning."""
        return self.calib.is_running()

    def on_tags(self, n: int, hits: list[Any]) -> None:
        """The TagCallback (main.cpp:822-826), on `cam`: calibration, per-tag chirps (the
        script cache is not ported); the seed profile also feeds PoseService (flow 2)."""
        self.calib.on_april_tags(n, hits)
        for h in hits[:n]:
            self.chime.notify_tag_id(h.id)
        if self.pose_svc is not None:
            self.pose_svc.on_april_tags(n, hits)

    def select_consumer(self, name: str) -> None:
        """`"cv"`: AprilTag, none, or another consumer (services/cv_consumers.make_consumer)."""
        if name == "apriltag":
            self.camera.set_consumer(self.apriltag)
        elif name == "none":
            self.camera.set_consumer(None)
        else:
            c = self.cv_inert.get(name)
            if c is None:
                c = self.cv_inert[name] = make_consumer(name)
            self.camera.set_consumer(c)

    def camera_text(self, cmd: TextCamera) -> None:
        """{"camera": on/off, "cv": ...} (main.cpp:760-768): resume/suspend, then the consumer."""
        if cmd.power == "on":
            self.camera.resume()
        elif cmd.power == "off":
            self.camera.suspend()
        if cmd.consumer is not None:
            self.select_consumer(cmd.consumer)

    def on_ws_text(self, cmd: TextCommand) -> None:
        """The text-command lambda (main.cpp:750-792), in async_tcp (vectors go to on_vector)."""
        if self.sleep_entry_in_progress.get():
            return
        if isinstance(cmd, TextCalibrate):
            if cmd.cancel:
                self.calib.cancel()
            else:
                self.calib.trigger()
                self.chime.play(CHIME_CALIB_START)
            return
        if isinstance(cmd, TextCmdIgnored):
            return
        if isinstance(cmd, TextCamera):
            if self.fixes.h22:  # fix h22: the camera calls wait in ws_cam_ctl, not async_tcp
                self.camera.ws_ctl.post(lambda: self.camera_text(cmd))
            else:
                self.camera_text(cmd)
            return
        if isinstance(cmd, TextSettings):
            m = self.runtime_cfg.motion
            changed = False
            if cmd.field_centric is not None:
                m.field_centric = cmd.field_centric
                changed = True
            if cmd.heading_hold_enabled is not None:
                m.heading_hold_enabled = cmd.heading_hold_enabled
                changed = True
            if changed:
                self.motion.configure(m)  # not saved (H14: copied while motion reads it)
            self.actuators.apply_ws_settings(cmd)  # handleWsText: servo1/2, buzzer, r+g+b

    # ---- loop (main.cpp:1079-1203) --------------------------------------------------------
    def loop(self) -> None:
        """One pass of loop() (firmware-tasks.md section 6), then vTaskDelay(2)."""
        self.loop_count += 1
        cost("loop.body")
        self.serial_shell()
        if self.minimal_boot:  # setup() returned early: only the USB and switch checks act
            self.usb_log()
            self.check_sleep_switch(millis())
            vTaskDelay(LOOP_DELAY_TICKS)
            return
        if self.setup_done_ms is None:
            vTaskDelay(LOOP_DELAY_TICKS)
            return
        now = millis()
        cfg = self.runtime_cfg
        sleeping = self.sleep_entry_in_progress.get()
        if self.espnow_mode or cfg.system.espnow_enabled:
            self.espnow.tick()
            if not self.power.system_enabled():
                self.power.set_system_enabled(True)
                self.motion.signal_power_restored()
            self.usb_log()
            self.update_battery_led(now)  # ESP-NOW mode's loop has the battery pulse too
            self.check_sleep_switch(now)
            self.low_battery(now)
            vTaskDelay(LOOP_DELAY_TICKS)
            return
        self.calib.tick()  # 2
        auto = cfg.system.auto_peripheral_power
        if not sleeping and not auto and not self.power.system_enabled():
            self.power.set_system_enabled(True)
            self.motion.signal_power_restored()
            Serial.println("[BugBot] Re-enabled system power in loop")
        self.usb_log()  # 4
        self.update_battery_led(now)
        if auto and not sleeping:
            self.auto_power(now)
        if now - self.last_power_log_ms > LOOP_TIMINGS.power_log_ms:
            self.last_power_log_ms = now
            p = self.power
            serial_printf("[PWR] usbRaw=%d usb=%d sleepRaw=%d enabled=%d ws=%u bat=%.2f\n",
                          digitalRead(p.usb_pin), p.usb_present(),
                          digitalRead(PINS.sleep_toggle), p.system_enabled(),
                          self.ws.client_count(), p.battery_volts())
        self.check_sleep_switch(now)
        self.low_battery(now)
        if self.fixes.h20:  # 9, fix h20: keyed on the commands, once per idle period
            self.idle_recalibration(now)
        elif self.motion.is_idle():  # 9: needs the sleep-quiesced flag: never true here [H20]
            if now - self.motion.last_non_zero_cmd_ms_ > GYRO_RECAL_IDLE_MS:
                self.odom.recalibrate_bias()
        self.midi.update()  # 10
        self.ws.poll()
        vTaskDelay(LOOP_DELAY_TICKS)

    def auto_power(self, now: int) -> None:
        """Rail wanted by motion, actuators or any WebSocket client; switch it accordingly.

        [H18] a setter in another task can claim the rail between the reads and the switch-off;
        fix h18 reads the claim count first and switches off only if no claim came since."""
        p = self.power
        seen = p.claims() if self.fixes.h18 else 0
        actuators = self.actuators.wants_peripheral_power(now)
        wanted = self.motion.wants_peripheral_power(now) or actuators \
            or self.ws.client_count() > 0
        on = p.system_enabled()
        if wanted and not on:
            p.set_system_enabled(True)
            self.motion.signal_power_restored()
        elif not wanted and on:
            if self.fixes.h18:
                p.release_if_unclaimed(seen)
            else:
                p.set_system_enabled(False)

    def idle_recalibration(self, now: int) -> None:
        """Fix h20: the gyro bias recalibration once the motion is idle (no non-zero command
        stored and none set for GYRO_RECAL_IDLE_MS), once per idle period, IMU ready."""
        last = self.motion.last_non_zero_cmd_ms_
        if last == self.recal_for_cmd_ms or now - last <= GYRO_RECAL_IDLE_MS:
            return
        L, T, R = self.motion.get_last_vec_cmd()
        if abs(L) + abs(T) + abs(R) > NONZERO_POWER or not self.odom.is_ready():
            return
        self.recal_for_cmd_ms = last
        self.odom.recalibrate_bias()  # ~1 s in loopTask while odom integrates (H12)

    def update_battery_led(self, now: int) -> None:
        """The USB battery pulse (main.cpp:450-501; services/battery_led.py)."""
        p = self.power
        self.battery_led.update(now, self.actuators, p.usb_present(), self.ws.client_count(),
                                self.ws.last_disconnect_ms(), self.midi.last_led_activity_ms(),
                                p.battery_volts)

    def usb_log(self) -> None:
        """The USB-state check: "usb init" on the first call, then every change (no debounce)."""
        usb = self.power.usb_present()
        if self.usb_state is None:
            serial_printf("[BugBot] usb init: %d\n", usb)
        elif usb != self.usb_state:
            serial_printf("[BugBot] usb transition: %d -> %d\n", self.usb_state, usb)
        self.usb_state = usb

    def debounced_sleep(self, now: int) -> bool:
        """80 ms debounce of the SLEEP level; the first call is never stable."""
        raw = digitalRead(PINS.sleep_toggle)
        if self.deb_raw is None or raw != self.deb_raw:
            self.deb_raw = raw
            self.deb_since_ms = now
            return False
        return raw == LOW and now - self.deb_since_ms >= LOOP_TIMINGS.sleep_debounce_ms

    def check_sleep_switch(self, now: int) -> None:
        """Debounced switch at SLEEP: set the RTC flag, restart 20 ms later (minimal boot)."""
        if not self.debounced_sleep(now):
            return
        Serial.println("[BugBot] Sleep switch moved to SLEEP")
        Serial.println("[BugBot] scheduling minimal sleep boot")
        self.actuators.led_off()
        delay(SLEEP_RESTART_MS)
        current_kernel().hw.setdefault("rtc_slow_mem", {})["boot_to_sleep"] = True
        delay(SLEEP_RESTART_MS)
        esp_restart()

    def low_battery(self, now: int) -> None:
        """At most every 60 s: 0.5 V < battery < 3.5 V -> LOW_BATTERY chime."""
        if now - self.last_low_batt_ms < LOOP_TIMINGS.low_battery_log_ms:
            return
        cost("loop.battery_read")
        v = self.power.battery_volts()
        if LOW_BATTERY_MIN_V < v < LOOP_TIMINGS.low_battery_v:
            self.chime.play(CHIME_LOW_BATTERY)
            self.last_low_batt_ms = now

    # ---- serial shell (main.cpp:947-1071) -------------------------------------------------
    def serial_shell(self) -> None:
        """The serial shell, the firmware's diagnostics (services/diag_service.py)."""
        self.diag.poll()

    def shell_line(self, line: str) -> None:
        """One serial command (main.cpp:947-1056)."""
        self.diag.handle(line)


# ---------------------------------------------------------------------- the entry


def make_fs(fs_root: str | None) -> LittleFS:
    """The LittleFS partition: a host directory, or (None) a board without a partition."""
    if fs_root is None:
        return LittleFS("/nonexistent-bugbot-littlefs", faults=FsFaults(FsFault.NO_PARTITION))
    return LittleFS(fs_root)


def current_firmware() -> Firmware | None:
    """The running boot's Firmware (its services), if setup has started."""
    return current_kernel().locals.get("firmware")


def make_app(fixes: FirmwareFixes = FAITHFUL, fs_root: str | None = None,
             profile: str | None = None) -> Callable[[], None]:
    """The app_main of the firmware: loopTask running setup() then loop().

    ``profile`` names the build (services/profiles.py: seed or shipped; None: the default).
    """
    prof = profile_of(profile)
    fs = make_fs(fs_root)
    box: list[Firmware | None] = [None]

    def setup() -> None:
        fw = Firmware(fixes, fs, prof)
        box[0] = fw
        current_kernel().locals["firmware"] = fw
        app.firmware = fw  # type: ignore[attr-defined]
        fw.setup()

    def loop() -> None:
        fw = box[0]
        assert fw is not None
        fw.loop()

    app = arduino_main(setup, loop)
    app.firmware = None  # type: ignore[attr-defined]
    app.fixes = fixes  # type: ignore[attr-defined]
    app.profile = prof.name  # type: ignore[attr-defined]
    return app


__all__ = ["CameraService", "DroidChime", "Firmware", "current_firmware", "make_app", "make_fs"]
