"""ESP-NOW mode (protocol-ws.md section 6): the boot selected by system.cfg, the session rules,
the deadman and lease, BLINK's loop block (H16), and a scenario's dongle frames driving the robot.
"""

from __future__ import annotations

import dataclasses
import struct
from pathlib import Path
from typing import Any

import pytest

from robot.assembly import Robot, build_robot
from robot.espnow_dongle import Dongle, decode_replies
from services.fixes import FirmwareFixes
from services.net.espnow_protocol import HEADER, MAGIC, MsgType, battery_percent
from tests.config_dirs import shipped_root
from world.scenario import EspNowMessage, default_scenario, parse_scenario

DEV = "0011223344556677"
KEY = "8899aabbccddeeff"
A = "02b0660000a1"
B = "02b0660000b2"


def provisioned_fs(root: Path, extra: str = "") -> Path:
    """A LittleFS image with the shipped files and ESP-NOW provisioned and enabled."""
    return shipped_root(root, {"system.cfg": f"espnow_enabled=1\ndevice_id={DEV}\n"
                                             f"pairing_key={KEY}\n{extra}"})


def lines(robot: Robot) -> list[tuple[float, str]]:
    k = robot.kernel
    return [(t / 1e6, line) for t, line in zip(k.log_times, k.log, strict=True)]


def replies(robot: Robot, mac: str, kind: int) -> list[tuple[float, Any]]:
    air = robot.kernel.hw["espnow"]
    return [(t / 1e6, f) for t, f in decode_replies(air, mac) if f.type == kind]


def near(times: list[float], expected: list[float], late_ms: float = 5.0) -> bool:
    """Each reply within ``late_ms`` after its request (loopTask answers on its next pass)."""
    return len(times) == len(expected) and all(0 <= t - e <= late_ms
                                               for t, e in zip(times, expected, strict=True))


def msg(name: str, sub: str | None = None, *args: Any, mac: str = A, **kw: Any) -> EspNowMessage:
    return EspNowMessage(name, sub, tuple(args), mac, **kw)


class Session:
    """One ESP-NOW boot with a scripted dongle; motion commands sampled at each instant."""

    def __init__(self, tmp: Path, plan: list[tuple[float, EspNowMessage]], until_ms: float,
                 raw: list[tuple[float, bytes]] = (), fixes: FirmwareFixes | None = None) -> None:
        sc = dataclasses.replace(default_scenario(), timeline=(), duration_ms=until_ms)
        self.robot = build_robot(sc, fs_root=provisioned_fs(tmp), profile="shipped",
                                 fixes=fixes)
        k = self.robot.kernel
        dongle: Dongle = k.hw["espnow_dongle"]
        for t, m in plan:
            dongle.schedule(m, t)
        for t, data in raw:
            k.hw["espnow"].transmit(data, A, at_ms=t)
        self.cmd: list[tuple[float, tuple[float, float, float]]] = []
        self.led: list[tuple[float, tuple[int, int, int]]] = []
        step = 10.0
        t = step
        while t <= until_ms:
            self.robot.run(until_ms=t)
            fw = self.robot.app.firmware
            if fw is not None:
                self.cmd.append((t, fw.motion.get_last_vec_cmd()))
                act = getattr(fw, "actuators", None)  # ActuatorService, when the boot has one
                if act is not None:
                    self.led.append((t, act.led_rgb()))
            t += step
        self.log = lines(self.robot)

    def cmd_at(self, t_ms: float) -> tuple[float, float, float]:
        return next(c for t, c in self.cmd if t >= t_ms)

    def first_stop_after(self, t_ms: float) -> float:
        return next(t for t, c in self.cmd if t > t_ms and c == (0.0, 0.0, 0.0))

    def line_times(self, text: str) -> list[float]:
        return [t for t, line in self.log if text in line]


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory) -> Session:
    plan = [
        (1500.0, msg("probe", device_id="ffffffffffffffff")),  # another robot: dropped
        (1510.0, msg("probe")),
        (1600.0, msg("claim", pairing_key="0000000000000000")),  # bad key: AUTH_FAIL(0)
        (1700.0, msg("claim", pairing_key="0000000000000000")),  # within 1 s: no reply
        (1800.0, msg("command", "stop")),  # before any claim: AUTH_FAIL(2)
        (2000.0, msg("claim")),
        (2100.0, msg("claim", mac=B)),  # owned by A: DENIED
        (2200.0, msg("claim")),  # the owner re-claims: a new token
        (2300.0, msg("command", "drive", 1, 0.5)),  # Fwd at 0.5, then silence: deadman
        (2700.0, msg("claim", pairing_key="0000000000000000")),  # > 1 s later: AUTH_FAIL(0)
        (3100.0, msg("command", "read", 4)),  # battery
        (3110.0, msg("command", "read", 3)),  # pose
        (3120.0, EspNowMessage("command", "read", (9,), A)),  # unknown sensor: no reply
        (3200.0, msg("command", "drive_vec", 0.0, 0.0, 0.4, mac=B)),  # not the owner
        (4000.0, msg("heartbeat")),  # the lease runs 10 s from here
        (15000.0, msg("claim")),
        (15100.0, msg("command", "drive_vec", 0.5, 0.0, 0.0)),
        (15200.0, msg("blink")),  # 720 ms in loopTask: the deadman comes late (H16)
    ]
    bad_version = HEADER.pack(MAGIC, 2, MsgType.PROBE, bytes.fromhex(DEV))
    return Session(tmp_path_factory.mktemp("espnow"), plan, 16600.0, [(3000.0, bad_version)])


def test_espnow_boot_has_no_ip_services(session: Session) -> None:
    text = [line for _, line in session.log]
    assert "[BugBot] ESP-NOW mode: WiFi/AP/WS/HTTP/mDNS/MIDI/UDP all DISABLED" in text
    assert f"[ESPNOW] up: mac=240ac4a1b2c3 ch=1 id={DEV}" in text
    assert not any(line.startswith(("[WiFi]", "[CameraAPI]", "[BugBot] IP=", "[PWR]"))
                   for line in text)
    fw = session.robot.app.firmware
    assert not fw.wifi.is_up() and not fw.net_ok
    assert not session.robot.net.outbox and not session.robot.net.clients  # no port-80 server


def test_probe_and_beacons(session: Session) -> None:
    acks = replies(session.robot, A, MsgType.PROBE_ACK)
    assert near([t for t, _ in acks], [1510])  # the other robot's PROBE got nothing
    assert session.line_times("[ESPNOW] PROBE from 02:b0:66:00:00:a1") == [pytest.approx(1510,
                                                                                        abs=3)]
    beacons = replies(session.robot, A, MsgType.BEACON)
    times = [t for t, _ in beacons]
    gaps = [b - a for a, b in zip(times, times[1:], strict=False)]
    assert len(beacons) >= 14 and all(g <= 1000 + 5 for g in gaps)
    status = {round(t): f.payload[0] for t, f in beacons}
    assert status[min(t for t in status if t > 2000)] == 1  # claimed
    assert beacons[0][1].payload[2:4] == b"\x01\x00"  # fw 1


def test_claim_deny_reclaim_and_auth_fails(session: Session) -> None:
    acks = replies(session.robot, A, MsgType.CLAIM_ACK)
    a_acks = [(t, f.payload[0], struct.unpack_from("<I", f.payload, 1)[0]) for t, f in acks]
    ok = [a for a in a_acks if a[1] == 0]
    assert near([t for t, _, _ in ok][:2], [2000, 2200])
    assert ok[0][2] != 0 and ok[1][2] != 0 and ok[0][2] != ok[1][2]  # a new token each time
    denied = replies(session.robot, B, MsgType.CLAIM_ACK)
    assert near([t for t, _ in denied], [2100])
    assert denied[0][1].payload == bytes([1, 0, 0, 0, 0])
    assert session.line_times("[ESPNOW] CLAIM DENIED (owned by another)") == \
        [pytest.approx(2100, abs=3)]
    fails_a = replies(session.robot, A, MsgType.AUTH_FAIL)
    assert near([t for t, _ in fails_a], [1600, 1800, 2700])  # 1700 was within the 1 s gap
    assert [f.payload[0] for _, f in fails_a] == [0, 2, 0]
    fails_b = replies(session.robot, B, MsgType.AUTH_FAIL)
    assert near([t for t, _ in fails_b], [3200]) and fails_b[0][1].payload[0] == 2


def test_drive_then_deadman(session: Session) -> None:
    assert session.cmd_at(2320) == pytest.approx((0.5, 0.0, 0.0))
    stop = session.first_stop_after(2320)
    assert 2800 <= stop <= 2830  # 500 ms without a COMMAND
    assert session.line_times("[ESPNOW] deadman: motors stopped (no command 500ms)")[0] == \
        pytest.approx(stop, abs=10)
    assert session.cmd_at(3220) == (0.0, 0.0, 0.0)  # B's vector was refused


def test_read_responses(session: Session) -> None:
    resp = replies(session.robot, A, MsgType.RESPONSE)
    assert near([t for t, _ in resp], [3100, 3110])  # sensor 9: no reply
    battery, pose = resp[0][1].payload, resp[1][1].payload
    assert battery[:2] == b"\0\0"  # req_id 0
    est = next(line for _, line in session.log if "Battery estimate:" in line)
    volts = float(est.split(": ")[1].split()[0])  # the ADC reads the same model every time
    assert abs(battery[2] - battery_percent(volts)) <= 1 and 0 < battery[2] < 100
    x, y, heading = struct.unpack("<fff", pose[2:])
    assert (x, y) == (0.0, 0.0) and -180.0 <= heading <= 180.0  # shipped: x/y stay 0


def test_version_drop_is_logged(session: Session) -> None:
    assert session.line_times("[ESPNOW] dropped: version 2 != 1") == [pytest.approx(3000,
                                                                                   abs=3)]


def test_lease_expiry_frees_and_beacons_free(session: Session) -> None:
    freed = session.line_times("[ESPNOW] -> FREE (lease expired)")
    assert len(freed) == 1 and 14000 < freed[0] <= 14010  # 10 s after the heartbeat
    beacons = replies(session.robot, A, MsgType.BEACON)
    at_free = [f.payload[0] for t, f in beacons if abs(t - freed[0]) < 1]
    assert at_free == [0]  # FREE, at once


def test_blink_blocks_the_loop_and_delays_the_deadman(session: Session) -> None:
    assert session.line_times("[ESPNOW] BLINK") == [pytest.approx(15200, abs=3)]
    assert session.cmd_at(15150) == pytest.approx((0.5, 0.0, 0.0))
    stop = session.first_stop_after(15150)
    # without the block the deadman stops at ~15600; BLINK's 6 x 120 ms end at ~15920 (H16)
    assert stop >= 15910
    assert session.line_times("[ESPNOW] deadman")[-1] >= 15910


def test_full_mailbox_drops_frames(tmp_path: Path) -> None:
    plan = [(1500.0, msg("probe", mac=f"02b0660001{i:02x}")) for i in range(10)]
    s = Session(tmp_path, plan, 1600.0)
    fw = s.robot.app.firmware
    assert len(s.line_times("[ESPNOW] PROBE from")) == 7  # 8 slots, one kept free
    assert fw.espnow.rx_dropped == 3


SCENARIO = """
name = "espnow-drive"
duration_ms = 7500
[[timeline]]
t_ms = 100
cmd = "serial"
text = "espnow_init"
[[timeline]]
t_ms = 4500
cmd = "espnow"
msg = "probe"
[[timeline]]
t_ms = 4600
cmd = "espnow"
msg = "claim"
""" + "".join(f"""
[[timeline]]
t_ms = {t}
cmd = "espnow"
msg = "command"
sub = "drive_vec"
long = 0.5
""" for t in range(4700, 6000, 150)) + """
[[timeline]]
t_ms = 6000
cmd = "espnow"
msg = "command"
sub = "stop"
"""


def test_scenario_provisions_espnow_and_drives_the_robot() -> None:
    """Serial espnow_init reboots into ESP-NOW mode; the dongle's frames drive the robot (fix
    h2: in the faithful build the ToF bring-up after the reboot holds the bus until ~5.9 s and
    then starves the motion task's 50 ms lock waits, H2)."""
    sc = parse_scenario(SCENARIO, "espnow-drive")
    robot = build_robot(sc, profile="shipped", fixes=FirmwareFixes(h2=True))
    try:
        robot.run(until_ms=4650)
        x0 = robot.world.pose().x_mm
        robot.run(until_ms=7500)
        log = lines(robot)
        text = [line for _, line in log]
        init = next(line for line in text if line.startswith("ESPNOW_INIT id="))
        dev = init.split("id=")[1][:16]
        assert "[CFG] espnow_init OK  -  rebooting into ESP-NOW mode" in text
        assert robot.kernel.boot_count == 1
        assert f"[ESPNOW] up: mac=240ac4a1b2c3 ch=1 id={dev}" in text
        assert any(line.startswith("[ESPNOW] CLAIM OK owner=02:b0:66:00:00:a1") for line in text)
        acks = replies(robot, "02b0660000a1", MsgType.PROBE_ACK)
        assert len(acks) == 1 and acks[0][1].device_id.hex() == dev
        assert robot.world.pose().x_mm - x0 > 100.0  # driven forward by ESP-NOW commands
        assert robot.app.firmware.motion.get_last_vec_cmd() == (0.0, 0.0, 0.0)
    finally:
        robot.close()


@pytest.mark.parametrize("fix", [False, True])
def test_blink_with_and_without_fix_h16(tmp_path: Path, fix: bool) -> None:
    plan = [(1500.0, msg("claim")), (1600.0, msg("command", "drive_vec", 0.5, 0.0, 0.0)),
            (1700.0, msg("blink")), (1800.0, msg("probe"))]
    s = Session(tmp_path, plan, 2700.0, fixes=FirmwareFixes(h16=fix))
    stop = s.first_stop_after(1610)
    probe_ack = [t for t, _ in replies(s.robot, A, MsgType.PROBE_ACK)]
    whites = [t for t, c in s.led if c == (255, 255, 255)]
    if s.led:  # the LED is observable where ActuatorService is ported: 3 flashes either way
        assert whites and 1700 <= whites[0] <= 1720 and whites[-1] < 2420
    if fix:
        assert 2100 <= stop <= 2130  # the deadman keeps its 500 ms
        assert near(probe_ack, [1800])
    else:
        assert stop >= 2410  # after the 720 ms of sleeps (H16)
        assert len(probe_ack) == 1 and probe_ack[0] >= 2410


def test_read_distance_is_the_nearest_strip_zone_in_cm(tmp_path: Path) -> None:
    """READ 0x01: the smallest non-zero value of LidarService's 4-zone strip, in cm (the robot
    faces the +x wall about 365 mm ahead of the sensor)."""
    plan = [(4400.0, msg("claim")), (4500.0, msg("command", "read", 1))]
    s = Session(tmp_path, plan, 4600.0)
    resp = replies(s.robot, A, MsgType.RESPONSE)
    assert near([t for t, _ in resp], [4500])
    (cm,) = struct.unpack("<f", resp[0][1].payload[2:6])
    assert 30.0 < cm < 50.0
