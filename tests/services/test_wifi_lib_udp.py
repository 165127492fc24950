"""WiFiLib + WiFiGlue (profile seed-udp): a host registers over UDP and decodes the PosePkt and
LidarPkt datagrams; the sends run inside WiFiLib's critical section (H21); shipped has none."""

from __future__ import annotations

import dataclasses
from typing import Any

import pytest

from emu.hooks import Monitor
from emu.udp_net import UdpNet
from robot.assembly import build_robot
from services.fixes import FirmwareFixes
from services.net.ws_codec import decode_outgoing
from services.net.ws_packets import LidarPacket, PosePacket
from services.wifi_lib import RX_PORT, TX_PORT
from world.scenario import default_scenario

HOST = ("192.168.4.2", 50000)
REGISTER_MS = 3000.0
END_MS = 6500.0


class SendsInCritical(Monitor):
    """For each UDP send: was WiFiLib.mux_ held on the sending core?"""

    def __init__(self) -> None:
        self.held: dict[int, bool] = {}
        self.sends: list[bool] = []

    def crit(self, t_ns: int, core: int, mux: Any, enter: bool, spin_ns: int) -> None:
        if getattr(mux, "name", "") == "WiFiLib.mux_":
            self.held[core] = enter

    def event(self, t_ns: int, actor: Any, kind: str, fields: dict[str, Any]) -> None:
        if kind == "udp_tx":
            core = getattr(actor, "core", None)
            self.sends.append(bool(self.held.get(core if isinstance(core, int) else 1)))


def run(profile: str, fixes: FirmwareFixes | None = None,
        end_ms: float = END_MS) -> tuple[Any, UdpNet, SendsInCritical]:
    mon = SendsInCritical()
    sc = dataclasses.replace(default_scenario(), timeline=(), duration_ms=end_ms)
    robot = build_robot(sc, profile=profile, monitors=[mon], fixes=fixes)
    udp = robot.kernel.hw["udp"] = UdpNet(robot.kernel)
    udp.host_send(RX_PORT, b"hello", HOST, at_ms=REGISTER_MS)
    robot.run(until_ms=end_ms)
    return robot, udp, mon


@pytest.fixture(scope="module")
def seed_udp() -> tuple[Any, UdpNet, SendsInCritical]:
    robot, udp, mon = run("seed-udp")
    yield robot, udp, mon
    robot.close()


def test_host_decodes_pose_and_lidar_datagrams(seed_udp: Any) -> None:
    robot, udp, _ = seed_udp
    log = list(robot.kernel.log)
    assert log.count("UDP RX (register) listening on 45100") == 1
    sent = udp.sent_to(TX_PORT)
    assert sent and all(d.dst == (HOST[0], TX_PORT) and d.src[1] == RX_PORT for d in sent)
    assert min(d.t_ns for d in sent) > REGISTER_MS * 1e6  # nothing before the host registered
    poses = [decode_outgoing(d.data) for d in sent if len(d.data) == 20]
    lidars = [decode_outgoing(d.data) for d in sent if len(d.data) == 76]
    assert poses and all(isinstance(p, PosePacket) for p in poses)
    assert [p.seq for p in poses] == list(range(len(poses)))
    gaps = [b.t_ms - a.t_ms for a, b in zip(poses, poses[1:], strict=False)]
    assert 19 <= sorted(gaps)[len(gaps) // 2] <= 22  # every 1000/udp_hz = 20 ms
    assert len(poses) >= 0.9 * (END_MS - REGISTER_MS) / 20
    assert lidars and all(isinstance(p, LidarPacket) and p.row == 3 for p in lidars)
    last = lidars[-1]
    assert last.vmask != 0 and last.hz == 30
    valid = [xw for i, xw in enumerate(last.xw) if last.vmask >> i & 1]
    assert valid and all(0.0 < v < 800.0 for v in valid)  # world x near the 555 mm arena


def test_sends_run_inside_the_critical_section_h21(seed_udp: Any) -> None:
    _, udp, mon = seed_udp
    assert mon.sends and len(mon.sends) == len(udp.sent_to(TX_PORT))
    assert all(mon.sends)  # WiFiLib.cpp:187-194: sendto with WiFiLib.mux_ held


def test_fix_h21_sends_after_the_critical_section() -> None:
    robot, udp, mon = run("seed-udp", FirmwareFixes(h21=True), end_ms=3600.0)
    try:
        sent = udp.sent_to(TX_PORT)
        assert len(sent) >= 20 and len(mon.sends) == len(sent) and not any(mon.sends)
        assert all(isinstance(decode_outgoing(d.data), PosePacket) for d in sent
                   if len(d.data) == 20)
    finally:
        robot.close()


def test_shipped_and_seed_never_start_wifilib() -> None:
    for profile in ("shipped", "seed"):
        sc = dataclasses.replace(default_scenario(), timeline=(), duration_ms=3500.0)
        robot = build_robot(sc, profile=profile)
        try:
            udp = robot.kernel.hw["udp"] = UdpNet(robot.kernel)
            udp.host_send(RX_PORT, b"hello", HOST, at_ms=3000.0)
            robot.run(until_ms=3500.0)
            assert not udp.outbox and udp.dropped == 1  # nobody bound 45100
            assert not any("UDP RX" in line for line in robot.kernel.log)
            names = {t.name for t in robot.kernel.tasks}
            assert not names & {"udp_rx", "udp_tx"}
        finally:
            robot.close()
