"""bugbot-emu serve, /ws over real sockets: pose packets at the firmware's rate, driving moves the
true pose, two clients, reconnects, a client vanishing mid-frame, a flood of malformed frames."""

from __future__ import annotations

import asyncio
import math
import random
import socket
import struct

import pytest

from robot.host_client import RobotClient
from robot.testing import served, status, truth, wait_until
from services.core.drive_defs import DriveDir
from services.net.ws_codec import PosePacket


@pytest.fixture(scope="module")
def srv():
    with served() as s:
        yield s


def ws_url(srv) -> str:
    return f"ws://127.0.0.1:{srv.ports['http']}/ws"


def serial(srv) -> list[str]:
    return srv.call(lambda: list(srv.host.k.log))


def test_pose_packets_at_the_firmware_rate(srv):
    async def go():
        async with RobotClient(ws_url(srv)) as bot:
            first = await bot.next_packet(PosePacket, 20)
            for _ in range(5):
                await bot.next_packet(PosePacket, 20)
            return first, bot.of_kind(PosePacket)
    first, poses = asyncio.run(go())
    assert len(poses) >= 6
    for a, b in zip(poses, poses[1:], strict=False):
        assert b.seq == a.seq + 1  # one per period, none lost
        assert 150 <= b.t_ms - a.t_ms <= 250  # 5 Hz telemetry_rate_hz: 200 ms of robot time
    assert first.seq > 10  # seq counts from the telemetry task's start, not from the connect


def test_driving_moves_the_true_pose_and_stop_stops(srv):
    async def drive(kind: str):
        async with RobotClient(ws_url(srv)) as bot:
            await bot.next_packet(PosePacket, 20)  # connected and served
            for _ in range(40):
                if kind == "text":
                    await bot.drive(0.6, 0.0, 0.0)
                elif kind == "vector":
                    await bot.vector(-0.6, 0.0, 0.0)
                else:
                    await bot.control(DriveDir.TURN_L, 0.8)
                await asyncio.sleep(0.03)
            await bot.stop()
            await asyncio.sleep(0.3)
    for kind, check in (("text", lambda a, b: b["x_mm"] - a["x_mm"] > 20),
                        ("vector", lambda a, b: a["x_mm"] - b["x_mm"] > 20),
                        ("control", lambda a, b: abs(b["yaw_deg"] - a["yaw_deg"]) > 10)):
        before = truth(srv)
        asyncio.run(drive(kind))
        after = truth(srv)
        assert check(before, after), (kind, before, after)
    still = truth(srv)
    import time
    time.sleep(0.5)
    later = truth(srv)
    assert abs(later["x_mm"] - still["x_mm"]) < 5 and later["t_ms"] > still["t_ms"]


def test_two_clients_reconnect_and_counter(srv):
    async def go():
        a = RobotClient(ws_url(srv))
        b = RobotClient(ws_url(srv))
        await a.connect()
        await b.connect()
        pa = await a.next_packet(PosePacket, 20)
        await b.next_packet(PosePacket, 20)
        await a.next_packet(PosePacket, 20)
        seqs_a = {p.seq for p in a.of_kind(PosePacket)}
        seqs_b = {p.seq for p in b.of_kind(PosePacket)}
        await a.close()
        await b.next_packet(PosePacket, 20)  # b still served after a left
        c = RobotClient(ws_url(srv))  # a reconnects as a new client
        await c.connect()
        await c.next_packet(PosePacket, 20)
        await b.close()
        await c.close()
        return pa, seqs_a, seqs_b
    pa, seqs_a, seqs_b = asyncio.run(go())
    assert seqs_a & seqs_b, "both clients get the same broadcasts"
    wait_until(lambda: status(srv)["robot_clients"] == [])
    log = serial(srv)
    connects = [line for line in log if line.startswith("[WS] CONNECT")]
    assert any("clients=2" in line for line in connects)
    assert [line for line in log if line.startswith("[WS] DISCONNECT")][-1].endswith("clients=0")


def _handshake(port: int) -> socket.socket:
    s = socket.create_connection(("127.0.0.1", port), timeout=10)
    s.sendall(b"GET /ws HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
              b"Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n")
    resp = b""
    while b"\r\n\r\n" not in resp:
        resp += s.recv(4096)
    assert resp.startswith(b"HTTP/1.1 101")
    return s


def _masked(opcode: int, payload: bytes) -> bytes:
    mask = b"\x01\x02\x03\x04"
    n = len(payload)
    head = bytes([0x80 | opcode])
    head += bytes([0x80 | n]) if n < 126 else bytes([0x80 | 126]) + struct.pack(">H", n)
    return head + mask + bytes(c ^ mask[i % 4] for i, c in enumerate(payload))


def test_client_vanishing_mid_frame_and_malformed_flood(srv):
    port = srv.ports["http"]
    before = status(srv)
    s = _handshake(port)
    s.sendall(_masked(2, b"\x42\x42" + b"\x00" * 9)[:7])  # half a control frame
    s.close()  # gone without a close frame
    rng = random.Random(17)
    junk = []
    for _ in range(200):
        n = rng.choice([0, 1, 2, 10, 11, 12, 17, 18, 19, 20, 44, 100, 300])
        junk.append(bytes(rng.randrange(256) for _ in range(n)))
    texts = ['', '{', 'null', '{"rot":"x"}', '{"cmd":1}', '\x00{"log":1}', '{"camera":', 'x' * 900]

    async def flood():
        async with RobotClient(f"ws://127.0.0.1:{port}/ws") as bot:
            for j in junk:
                if len(j) == 11:
                    j = b"\x00\x00" + j[2:]  # never a valid control magic
                if len(j) == 18:
                    j = b"\x00\x00" + j[2:]
                await bot.send_binary(j)
            for t in texts:
                await bot.send_text(t)
            # the robot keeps running and valid input afterwards still works
            await bot.next_packet(PosePacket, 20)
            a = truth(srv)
            b = a
            for _ in range(300):  # up to ~9 s of wall time on a loaded machine
                await bot.drive(0.7, 0.0, 0.0)
                await asyncio.sleep(0.03)
                b = truth(srv)
                if math.hypot(b["x_mm"] - a["x_mm"], b["y_mm"] - a["y_mm"]) > 15:
                    break
            await bot.stop()
            return a, b
    a, b = asyncio.run(flood())
    assert math.hypot(b["x_mm"] - a["x_mm"], b["y_mm"] - a["y_mm"]) > 15, (a, b)  # it drove
    st = status(srv)
    assert st["ended"] is False and st["findings"] == []
    assert st["inputs"] > before["inputs"] + len(junk)
    fw_stats = srv.call(lambda: srv.host.firmware().ws.stats)
    assert fw_stats.rx_rejected + fw_stats.rx_ignored >= len(junk) - 5  # empty ones: ignored
