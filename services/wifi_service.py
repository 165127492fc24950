"""WiFiService: Wi-Fi bring-up (STA and/or AP), the web server start, and the `net_tx` task.

svc-vision.md section 8 (WiFiService.cpp:44-242). `start` = a full stop (five 100 ms sleeps)
+ 100 ms, STA if enabled with an SSID (50 ms, connect, 50 ms polls up to the timeout), AP if
enabled (50 ms when AP-only), then TX power and the port-80 server (WebWS.begin, which starts
async_tcp). `start_with_telemetry` also re-registers the control and vector callbacks with only
the sleep-entry guard (dropping main.cpp's calibration guard, H6) and creates `net_tx` (12 KiB
PSRAM, priority 2, core 1): every 5 ms, in this order, the 30 s STA reconnect check, the pose if
due (period 1000/telemetry_rate_hz, deadlines advance by one period so a late task bursts), the
battery text every 10 s, and WebSocket housekeeping. Nothing else is sent (no LiDAR or map).
A pose whose sendMtx_ take times out (20 ms) is dropped and its seq skipped (H22b); fix h22
keeps it due, so the next 5 ms pass sends it (same seq, the pose read again).

The radio is emulated: the AP always comes up unless its password has 1-7 characters (the
driver rejects it); a station joins an SSID listed in ``k.hw["wifi_networks"]`` ({ssid:
password}) after `STA_ASSOC_MS`, otherwise it waits out the timeout.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from emu.arduino import Serial, millis
from emu.freertos import pdMS_TO_TICKS, vTaskDelay, vTaskDelete
from emu.kernel import current_kernel
from services.config.app_config import consumer_telemetry_period_ms
from services.config.robot_config import TELEMETRY
from services.costs import cost
from services.fixes import FAITHFUL, FirmwareFixes
from services.net.web_ws import SEND_TIMEOUT, WebWS
from services.net.ws_text import BatteryText
from services.util.c_printf import serial_printf
from services.util.task_util import STACK_KB, CreateTaskPSRAM

TASK_NAME = "net_tx"
TASK_STACK = STACK_KB(12)
TASK_PRIO = 2
TASK_CORE = 1
STOP_STEP_MS = 100
START_SETTLE_MS = 100
MODE_SETTLE_MS = 50
STA_POLL_MS = 50
STA_ASSOC_MS = 1500  # emulation: association time when the network exists (estimate)
TX_POWER_DBM = 15
AP_IP = "192.168.4.1"
STA_IP = "192.168.1.50"  # emulation: the address a joined station reports
STA_RSSI_DBM = -55  # emulation: the signal a joined station reports
WIFI_MODE = {"off": 0, "sta": 1, "ap": 2, "ap+sta": 3}  # wifi_mode_t
WL_CONNECTED, WL_DISCONNECTED, WL_STOPPED = 3, 6, 254  # wl_status_t (Arduino-ESP32 3.x)


def _due(now: int, deadline: int) -> bool:
    """Wrap-safe `(int32_t)(now - deadline) >= 0` on millis."""
    return ((now - deadline) & 0xFFFFFFFF) < 0x80000000


@dataclass
class TelemetryStats:
    """Test-side counters (not firmware state)."""

    passes: int = 0
    poses: int = 0
    batteries: int = 0
    reconnects: int = 0
    pose_retries: int = 0  # fix h22: poses sent again after a sendMtx_ timeout
    pose_ns: list[int] = field(default_factory=list)


class WiFiService:
    """Wi-Fi modes, the web server start and the telemetry task."""

    def __init__(self, fixes: FirmwareFixes = FAITHFUL) -> None:
        self.fixes = fixes
        self.sta_enabled = True
        self.ap_enabled = True
        self.sta_ssid = ""
        self.sta_pass = ""
        self.wifi_sleep = False
        self.ap_ssid = "BugBot"
        self.ap_pass = "changeme123"
        self.sta_timeout_ms = 15000
        self.hostname = ""
        self.started = False
        self.sta_connected = False
        self.ap_up = False
        self.mode = "off"
        self.task: Any = None
        self.ws: WebWS | None = None
        self.pose: Any = None
        self.lidar: Any = None
        self.motion: Any = None
        self.power: Any = None
        self.pose_period_ms = 1000
        self.lidar_hz = 0
        self.scan_telemetry: Any = None  # seed profile: services.scan_telemetry.ScanTelemetry
        self.sleep_guard: Callable[[], bool] = lambda: False
        self.calib_guard: Callable[[], bool] | None = None  # fix h6: main.cpp's check
        self.stats = TelemetryStats()

    # ---- configuration --------------------------------------------------------------------
    def configure(self, sta_enabled: bool, ap_enabled: bool, sta_ssid: str, sta_pass: str,
                  wifi_sleep: bool, ap_ssid: str, ap_pass: str, sta_timeout_ms: int) -> None:
        """Copy the runtime Wi-Fi settings."""
        self.sta_enabled = bool(sta_enabled)
        self.ap_enabled = bool(ap_enabled)
        self.sta_ssid, self.sta_pass = sta_ssid, sta_pass
        self.wifi_sleep = bool(wifi_sleep)
        self.ap_ssid, self.ap_pass = ap_ssid, ap_pass
        self.sta_timeout_ms = int(sta_timeout_ms)

    def set_hostname(self, name: str) -> None:
        """Station hostname (and mDNS name)."""
        self.hostname = name

    # ---- start / stop ---------------------------------------------------------------------
    def start(self, ws: WebWS) -> bool:
        """Bring the radio up and start the web server; false if neither STA nor AP came up."""
        self.ws = ws
        self.stop()
        vTaskDelay(pdMS_TO_TICKS(START_SETTLE_MS))
        if not self.sta_enabled and not self.ap_enabled:
            Serial.println("[WiFi] Both STA and AP disabled")
            return False
        if self.sta_enabled:
            if not self.sta_ssid:
                Serial.println("[WiFi] STA skipped: SSID is blank")
            else:
                serial_printf("[WiFi] STA: SSID='%s'\n", self.sta_ssid)
                self.mode = "ap+sta" if self.ap_enabled else "sta"
                vTaskDelay(pdMS_TO_TICKS(MODE_SETTLE_MS))
                self.sta_connected = self._sta_connect()
                if self.sta_connected:
                    serial_printf("[WiFi] STA up: %s RSSI=%d dBm\n", STA_IP, STA_RSSI_DBM)
                else:
                    Serial.println("[WiFi] STA connect FAILED")
        if self.ap_enabled:
            serial_printf("[WiFi] AP: SSID='%s'\n", self.ap_ssid)
            if not self.sta_enabled or not self.sta_ssid:
                self.mode = "ap"
                vTaskDelay(pdMS_TO_TICKS(MODE_SETTLE_MS))
            self.ap_up = not (0 < len(self.ap_pass) < 8)
            if self.ap_up:
                serial_printf("[WiFi] AP up: %s\n", AP_IP)
            else:
                Serial.println("[WiFi] AP start FAILED")
        if not self.sta_connected and not self.ap_up:
            return False
        self.started = True
        return ws.begin()

    def _status(self) -> int:
        """WiFi.status() as wl_status_t: stopped unless the station part runs."""
        if "sta" not in self.mode:
            return WL_STOPPED
        return WL_CONNECTED if self.sta_connected else WL_DISCONNECTED

    def _sta_connect(self) -> bool:
        nets = current_kernel().hw.get("wifi_networks") or {}
        ok = nets.get(self.sta_ssid) == self.sta_pass
        t0 = millis()
        while True:
            if ok and millis() - t0 >= STA_ASSOC_MS:
                return True
            if millis() - t0 >= self.sta_timeout_ms:
                return False
            vTaskDelay(pdMS_TO_TICKS(STA_POLL_MS))

    def start_with_telemetry(self, ws: WebWS, pose: Any, lidar: Any, motion: Any, power: Any,
                             pose_hz: int, lidar_hz: int) -> bool:
        """start, then the guard-less control/vector callbacks and the net_tx task."""
        if not self.start(ws):
            return False
        self.pose, self.lidar, self.motion, self.power = pose, lidar, motion, power
        guard = self.sleep_guard

        def on_control(d: int, speed: float) -> None:
            if not guard():
                motion.set_command(d, speed)

        calib = self.calib_guard  # None in the firmware: no calibration guard here (H6)

        def on_vector(lon: float, lat: float, rot: float) -> None:
            if not guard() and not (calib is not None and calib()):
                motion.set_command_vec(lon, lat, rot)

        ws.on_control(on_control)
        ws.on_motion_vec(on_vector)
        self.pose_period_ms = consumer_telemetry_period_ms(pose_hz)
        self.lidar_hz = lidar_hz  # stored, never used
        out: list[Any] = [None]
        if not CreateTaskPSRAM(self._net_tx, TASK_NAME, TASK_STACK, None, TASK_PRIO, TASK_CORE,
                               out):
            Serial.println("[WiFi] TX task create FAILED")
            return False
        self.task = out[0]
        serial_printf("[WiFi] TX task started (pose=%lu Hz, lidar=%lu Hz)\n", pose_hz, lidar_hz)
        return True

    def stop(self) -> None:
        """Delete net_tx, then STA disconnect, AP stop, driver disconnect/stop, Wi-Fi off."""
        serial_printf("[WiFi] stop(): before mode=%d status=%d\n", WIFI_MODE[self.mode],
                      self._status())
        if self.task is not None:
            vTaskDelete(self.task)  # plain delete of a WithCaps task: leaks its stack (H9)
            self.task = None
            Serial.println("[WiFi] tx task deleted")
        self.started = False
        for _ in range(5):
            vTaskDelay(pdMS_TO_TICKS(STOP_STEP_MS))
        self.sta_connected = False
        self.ap_up = False
        self.mode = "off"
        serial_printf("[WiFi] stop(): after mode=%d status=%d\n", WIFI_MODE[self.mode],
                      self._status())

    def is_up(self) -> bool:
        """Started and STA connected or AP active."""
        return self.started and (self.sta_connected or self.ap_up)

    def ip(self) -> str:
        """STA address when connected, else the AP address."""
        return STA_IP if self.sta_connected else AP_IP

    def reconnect(self) -> None:
        """Ask the driver to re-join (the emulated join succeeds later if the network exists)."""
        self.stats.reconnects += 1
        nets = current_kernel().hw.get("wifi_networks") or {}
        self.sta_connected = nets.get(self.sta_ssid) == self.sta_pass

    # ---- net_tx ---------------------------------------------------------------------------
    def _net_tx(self, _arg: Any) -> None:
        ws = self.ws
        assert ws is not None
        t = TELEMETRY
        now = millis()
        next_pose = now + self.pose_period_ms
        next_batt = now + t.battery_period_ms
        next_reconn = now + t.sta_reconnect_check_ms
        seq = 0
        st = self.stats
        k = current_kernel()
        scan = self.scan_telemetry  # seed profile only: the shipped task sends no scan or map
        scan_period = consumer_telemetry_period_ms(self.lidar_hz)
        next_scan = now + scan_period
        while True:
            now = millis()
            st.passes += 1
            if _due(now, next_reconn):
                next_reconn += t.sta_reconnect_check_ms
                if "sta" in self.mode and not self.sta_connected:
                    serial_printf("[WiFi] TX: STA link lost (status=%d), reconnecting\u2026\n",
                                  self._status())
                    self.reconnect()
            if _due(now, next_pose):
                cost("net_tx.pose")
                p = self.pose.get()
                if self.fixes.h22:  # fix h22: a pose whose sendMtx_ take timed out stays due
                    late = ws.send_pose_status(seq, now, p.x_mm, p.y_mm,
                                               p.yaw_rad) == SEND_TIMEOUT
                else:
                    ws.send_pose(seq, now, p.x_mm, p.y_mm, p.yaw_rad)  # H22b: dropped on a timeout
                    late = False
                if late:
                    st.pose_retries += 1  # the next 5 ms pass sends it (same seq, fresh pose)
                else:
                    seq = (seq + 1) & 0xFFFFFFFF
                    next_pose += self.pose_period_ms
                    st.poses += 1
                    st.pose_ns.append(k.now_ns)
            if scan is not None and _due(now, next_scan):
                next_scan += scan_period
                scan.run_pass(ws, now)
            if _due(now, next_batt):
                cost("net_tx.battery")
                v = self.power.battery_volts() if self.power is not None else 0.0
                ws.send_text(BatteryText(v).encode())
                next_batt += t.battery_period_ms
                st.batteries += 1
            ws.poll()
            vTaskDelay(pdMS_TO_TICKS(t.loop_ms))

