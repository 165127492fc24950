"""EspNowService: the ESP-NOW comms mode the firmware boots with ``espnow_enabled=1``.

protocol-ws.md section 6, firmware-tasks.md sections 4-6, firmware-locking.md H16/H23,
serial-log.md (EspNowService.cpp). `begin` (setup, loopTask) puts the Wi-Fi radio in station
mode without association on ``espnow_channel`` (0 -> 1), starts ESP-NOW, registers the receive
callback and the broadcast peer and prints ``[ESPNOW] up: ...``. The receive callback
(EspNowService.cpp:111-124) runs on the Wi-Fi core and copies each frame into an 8-slot ring
(7 usable; a full ring drops the frame); `tick` (loopTask, :131-168) drains the ring and
handles each frame, then runs the 500 ms motion deadman, the 10 s lease and the 1 s beacon.

Session rules as protocol-ws.md lists them: ownership by source MAC; a wrong key gets
AUTH_FAIL(0) at most once per second per sender; COMMAND/HEARTBEAT/RELEASE from a MAC that is
not the owner get AUTH_FAIL(2); the session token is issued but never checked; any COMMAND
renews lease and deadman, HEARTBEAT only the lease; BLINK blocks loopTask about 720 ms (H16;
fix ``h16`` steps the same flashes from `tick` instead, so the ring, the deadman and the lease
keep running). The ring's unordered head publication (H16's "possible" part) cannot reorder on
the emulator's sequentially consistent memory, so it is not reproduced.

Not ported, each named where it happens: ScriptService (SCRIPT_BEGIN/CHUNK/RUN/STOP are
dropped: the MicroPython VM and its `ScriptTask` are out of this port), PHOTO (reserved,
ignored as in the firmware). LED/SERVO/BUZZER and BLINK's flashes go to the boot's
ActuatorService (`actuators`, wired in setup).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from typing import Any

from emu.arduino import Serial, delay, millis
from emu.espnow_air import (
    BROADCAST,
    ESP_OK,
    esp_now_add_peer,
    esp_now_init,
    esp_now_register_recv_cb,
    esp_now_send,
    esp_wifi_get_mac,
)
from emu.kernel import current_kernel
from services.config.app_config import consumer_espnow_channel, consumer_hex_id
from services.costs import cost
from services.fixes import FAITHFUL, FirmwareFixes
from services.net.espnow_protocol import (
    AUTH_TYPES,
    FW_VERSION,
    HEADER,
    MAGIC,
    MAX_FRAME,
    VERSION,
    AuthFailReason,
    CommandSub,
    EspNowCommand,
    EspNowFrame,
    MsgType,
    ReadSensor,
    battery_percent,
    decode_command,
)
from services.net.rejection import Rejected
from services.util.c_printf import serial_printf

MAILBOX_SLOTS = 8  # EspNowService.h: 8 slots, one kept free (7 usable)
BEACON_MS = 1000
DEADMAN_MS = 500
LEASE_MS = 10_000
AUTH_FAIL_GAP_MS = 1000
VERSION_LOG_GAP_MS = 2000
BLINK_ON_MS = 120
BLINK_OFF_MS = 120
BLINK_TIMES = 3
STATUS_FREE, STATUS_CLAIMED = 0, 1
CLAIM_OK, CLAIM_DENIED = 0, 1
WHITE = (255, 255, 255)
MOTION_SUBS = frozenset({CommandSub.DRIVE, CommandSub.DRIVE_VEC, CommandSub.STOP})
ACTUATOR_SUBS = frozenset({CommandSub.LED, CommandSub.SERVO, CommandSub.BUZZER})
SCRIPT_SUBS = frozenset({CommandSub.SCRIPT_BEGIN, CommandSub.SCRIPT_CHUNK,
                         CommandSub.SCRIPT_RUN, CommandSub.SCRIPT_STOP})


def _mac_colon(mac: bytes) -> str:
    return ":".join(f"{b:02x}" for b in mac)


class EspNowService:
    """EspNowService.cpp: radio start, the receive ring, the session and its timers."""

    def __init__(self, fixes: FirmwareFixes = FAITHFUL) -> None:
        self.fixes = fixes
        self.blink_start_ms_: int | None = None  # fix h16: the sequence tick advances
        self.blink_step_ = -1
        self.blink_restore_: tuple[int, int, int] = (0, 0, 0)
        self.device_id_ = bytes(8)
        self.pairing_key_ = bytes(8)
        self.channel_ = 1
        self.started_ = False
        self.ring_: list[tuple[bytes, bytes] | None] = [None] * MAILBOX_SLOTS
        self.head_ = 0  # written by the receive callback (Wi-Fi core)
        self.tail_ = 0  # written by tick (loopTask)
        self.rx_dropped = 0
        self.owner_: bytes | None = None
        self.token_ = 0
        self.last_cmd_ms_ = 0
        self.last_lease_ms_ = 0
        self.motion_active_ = False
        self.last_beacon_ms_: int | None = None
        self.last_fail_mac_: bytes | None = None
        self.last_fail_ms_ = 0
        self.last_version_log_ms_: int | None = None
        self.motion: Any = None
        self.lidar: Any = None
        self.pose: Any = None
        self.power: Any = None
        self.actuators: Any = None
        self.sleeping: Callable[[], bool] = lambda: False
        self.handled = 0
        self.ignored_script = 0

    # ---- setup ----------------------------------------------------------------------------
    def wire(self, motion: Any, lidar: Any, pose: Any, power: Any, actuators: Any = None,
             sleeping: Callable[[], bool] | None = None) -> None:
        """main.cpp:656-659: the services ESP-NOW commands reach."""
        self.motion, self.lidar, self.pose, self.power = motion, lidar, pose, power
        self.actuators = actuators
        if sleeping is not None:
            self.sleeping = sleeping

    def begin(self, device_id: str, pairing_key: str, channel: int) -> bool:
        """Radio in STA mode (no association, no power save) on the channel, ESP-NOW up."""
        self.device_id_ = consumer_hex_id(device_id)
        self.pairing_key_ = consumer_hex_id(pairing_key)
        self.channel_ = consumer_espnow_channel(channel)
        cost("espnow.radio_up")
        if esp_now_init(self.channel_) != ESP_OK:
            Serial.println("[ESPNOW] esp_now_init FAILED")
            return False
        esp_now_register_recv_cb(self._on_recv)
        if esp_now_add_peer(BROADCAST) != ESP_OK:
            Serial.println("[ESPNOW] add broadcast peer FAILED (continuing)")
        mac = esp_wifi_get_mac()
        serial_printf("[ESPNOW] up: mac=%02x%02x%02x%02x%02x%02x ch=%u "
                      "id=%02x%02x%02x%02x%02x%02x%02x%02x\n", *mac, self.channel_,
                      *self.device_id_)
        self.started_ = True
        return True

    # ---- receive callback (Wi-Fi core) ----------------------------------------------------
    def _on_recv(self, src: bytes, data: bytes) -> None:
        """Copy into the ring and publish the head; a full ring (or a bad length) drops it."""
        cost("espnow.rx_copy")
        if not data or len(data) > MAX_FRAME:
            return
        nxt = (self.head_ + 1) % MAILBOX_SLOTS
        if nxt == self.tail_:
            self.rx_dropped += 1
            return
        self.ring_[self.head_] = (bytes(src), bytes(data))
        self.head_ = nxt

    # ---- loopTask -------------------------------------------------------------------------
    def tick(self) -> None:
        """Drain the ring, then the deadman, the lease and the beacon (EspNowService.cpp:131)."""
        if not self.started_:
            return
        cost("espnow.tick")
        while self.tail_ != self.head_:
            slot = self.ring_[self.tail_]
            self.ring_[self.tail_] = None
            self.tail_ = (self.tail_ + 1) % MAILBOX_SLOTS
            if slot is not None:
                self._handle(*slot)
        now = millis()
        if self.blink_start_ms_ is not None:
            self._blink_advance(now)
        if self.owner_ is not None and self.motion_active_ \
                and now - self.last_cmd_ms_ > DEADMAN_MS:
            self._stop_motion()
            Serial.println("[ESPNOW] deadman: motors stopped (no command 500ms)")
        if self.owner_ is not None and now - self.last_lease_ms_ > LEASE_MS:
            self._free("lease expired")
            now = millis()
        if self.last_beacon_ms_ is None or now - self.last_beacon_ms_ >= BEACON_MS:
            self._beacon(now)

    def _beacon(self, now: int) -> None:
        self.last_beacon_ms_ = now
        status = STATUS_FREE if self.owner_ is None else STATUS_CLAIMED
        payload = bytes([status, self._battery_pct()]) + FW_VERSION.to_bytes(2, "little")
        self._send(BROADCAST, MsgType.BEACON, payload)

    def _battery_pct(self) -> int:
        return battery_percent(self.power.battery_volts()) if self.power is not None else 0

    def _send(self, mac: bytes, ftype: int, payload: bytes = b"") -> None:
        cost("espnow.send")
        if mac != BROADCAST:
            esp_now_add_peer(mac)
        frame = HEADER.pack(MAGIC, VERSION, ftype, self.device_id_) + payload
        esp_now_send(mac, frame[:MAX_FRAME])

    def _stop_motion(self) -> None:
        self.motion_active_ = False
        if self.motion is not None:
            self.motion.set_command_vec(0.0, 0.0, 0.0)

    def _free(self, why: str) -> None:
        """Stop, free the robot and beacon FREE at once (EspNowService.cpp:426-437)."""
        self._stop_motion()
        self.owner_ = None
        self.token_ = 0
        serial_printf("[ESPNOW] -> FREE (%s)\n", why)
        self._beacon(millis())

    def _auth_fail(self, mac: bytes, reason: int) -> None:
        self._send(mac, MsgType.AUTH_FAIL, bytes([reason]))

    def _handle(self, src: bytes, data: bytes) -> None:
        """One frame from the ring (EspNowService.cpp:200-300)."""
        cost("espnow.frame")
        self.handled += 1
        if len(data) < HEADER.size or data[0] != MAGIC:
            return
        now = millis()
        if data[1] != VERSION:
            if self.last_version_log_ms_ is None or \
                    now - self.last_version_log_ms_ >= VERSION_LOG_GAP_MS:
                self.last_version_log_ms_ = now
                serial_printf("[ESPNOW] dropped: version %u != %u\n", data[1], VERSION)
            return
        ftype = data[2]
        if data[3:11] != self.device_id_:
            return
        if ftype in AUTH_TYPES:
            if len(data) < HEADER.size + 12:
                return
            key = data[11:19]
            if key != self.pairing_key_:
                if src != self.last_fail_mac_ or now - self.last_fail_ms_ >= AUTH_FAIL_GAP_MS:
                    self.last_fail_mac_, self.last_fail_ms_ = src, now
                    self._auth_fail(src, AuthFailReason.BAD_KEY)
                return
            frame = EspNowFrame(ftype, data[3:11], data[23:], key,
                                int.from_bytes(data[19:23], "little"))
        else:
            frame = EspNowFrame(ftype, data[3:11], data[11:])
        if ftype == MsgType.PROBE:
            serial_printf("[ESPNOW] PROBE from %02x:%02x:%02x:%02x:%02x:%02x\n", *src)
            status = STATUS_FREE if self.owner_ is None else STATUS_CLAIMED
            self._send(src, MsgType.PROBE_ACK, bytes([status, self._battery_pct()]))
        elif ftype == MsgType.BLINK:
            self._blink()
        elif ftype == MsgType.CLAIM:
            self._claim(src, now)
        elif ftype in (MsgType.COMMAND, MsgType.HEARTBEAT, MsgType.RELEASE):
            if self.owner_ is None or src != self.owner_:
                self._auth_fail(src, AuthFailReason.NO_CLAIM)
                return
            self.last_lease_ms_ = now
            if ftype == MsgType.COMMAND:
                self.last_cmd_ms_ = now
                self._command(src, frame.payload)
            elif ftype == MsgType.RELEASE:
                self._free("RELEASE")

    def _claim(self, src: bytes, now: int) -> None:
        if self.owner_ is None or self.owner_ == src:
            rng = current_kernel().rng("espnow.token")
            token = 0
            while token == 0:
                token = rng.getrandbits(32)
            self.owner_, self.token_ = src, token
            self.last_cmd_ms_ = self.last_lease_ms_ = now
            serial_printf("[ESPNOW] CLAIM OK owner=%02x:%02x:%02x:%02x:%02x:%02x token=%08lx\n",
                          *src, token)
            self._send(src, MsgType.CLAIM_ACK, bytes([CLAIM_OK]) + token.to_bytes(4, "little"))
        else:
            Serial.println("[ESPNOW] CLAIM DENIED (owned by another)")
            self._send(src, MsgType.CLAIM_ACK, bytes([CLAIM_DENIED]) + bytes(4))

    def _blink(self) -> None:
        """White 3 x (120 ms on, 120 ms off) in loopTask, then the LED as it was (H16)."""
        Serial.println("[ESPNOW] BLINK")
        act = self.actuators
        before = act.led_rgb() if act is not None else (0, 0, 0)
        if self.fixes.h16:  # fix h16: the same flashes, stepped by tick without blocking
            self.blink_start_ms_, self.blink_step_, self.blink_restore_ = millis(), -1, before
            self._blink_advance(millis())
            return
        for _ in range(BLINK_TIMES):
            if act is not None:
                act.set_led(*WHITE)
            delay(BLINK_ON_MS)
            if act is not None:
                act.set_led(0, 0, 0)
            delay(BLINK_OFF_MS)
        if act is not None:
            act.set_led(*before)

    def _blink_advance(self, now: int) -> None:
        """Fix h16: show the flash step ``now`` falls in; restore the LED after the last."""
        start = self.blink_start_ms_
        assert start is not None
        step = (now - start) // BLINK_ON_MS
        if step == self.blink_step_:
            return
        self.blink_step_ = step
        act = self.actuators
        if step >= 2 * BLINK_TIMES:
            self.blink_start_ms_ = None
            if act is not None:
                act.set_led(*self.blink_restore_)
        elif act is not None:
            act.set_led(*(WHITE if step % 2 == 0 else (0, 0, 0)))

    def _command(self, src: bytes, payload: bytes) -> None:
        """A COMMAND from the owner (EspNowService.cpp:288-422)."""
        cmd = decode_command(payload)
        if isinstance(cmd, Rejected):
            return
        sub = cmd.sub
        if sub in MOTION_SUBS:
            if self.sleeping():
                return  # g_sleepEntryInProgress: motion commands are ignored
            vec = cmd.drive_vector()
            assert vec is not None
            self.motion_active_ = any(v != 0.0 for v in vec)
            if self.motion is not None:
                self.motion.set_command_vec(*vec)
        elif sub in ACTUATOR_SUBS:
            self._actuate(sub, cmd.args)
        elif sub == CommandSub.READ:
            self._read(src, cmd)
        elif sub in SCRIPT_SUBS:
            self.ignored_script += 1  # ScriptService is not ported
        # PHOTO: reserved, ignored

    def _actuate(self, sub: int, args: tuple[Any, ...]) -> None:
        """LED, SERVO (angle clamped 0..180; index 0 -> servo 1, else 2), BUZZER (0 = off)."""
        act = self.actuators
        if act is None:
            return
        if sub == CommandSub.LED:
            act.set_led(*args)
        elif sub == CommandSub.SERVO:
            index, angle = args
            a = 0.0 if math.isnan(angle) else min(180.0, max(0.0, float(angle)))
            (act.set_servo1_deg if index == 0 else act.set_servo2_deg)(a)
        elif args[0] == 0:
            act.buzzer_off()
        else:
            act.set_buzzer_tone(int(args[0]))

    def _read(self, src: bytes, cmd: EspNowCommand) -> None:
        """READ: a RESPONSE (req_id 0) with the sensor's data; an unknown id gets none."""
        (sensor,) = cmd.args
        data: bytes
        if sensor == ReadSensor.DISTANCE:
            strip = [0, 0, 0, 0]
            ok = self.lidar is not None and self.lidar.get_strip(strip)
            vals = [v for v in strip if v > 0] if ok else []
            cm = min(vals) / 10.0 if vals else -1.0
            data = _f32(cm)
        elif sensor == ReadSensor.HEADING:
            data = _f32(self._heading_deg())
        elif sensor == ReadSensor.POSE:
            p = self.pose.get()
            data = _f32(p.x_mm) + _f32(p.y_mm) + _f32(self._heading_deg())
        elif sensor == ReadSensor.BATTERY:
            data = bytes([self._battery_pct()])
        else:
            return
        self._send(src, MsgType.RESPONSE, (0).to_bytes(2, "little") + data)

    def _heading_deg(self) -> float:
        yaw = self.pose.get().yaw_rad
        deg = math.degrees(yaw)
        return (deg + 180.0) % 360.0 - 180.0 if abs(deg) > 180.0 else deg

    def is_owned(self) -> bool:
        """A host holds the session."""
        return self.owner_ is not None


def _f32(x: float) -> bytes:
    return struct.pack("<f", x)
