"""The asyncio host client: what it sends is the UIs' frames byte for byte, and every robot
message kind arrives decoded into its dataclass (against a small aiohttp stand-in server)."""

from __future__ import annotations

import asyncio

from aiohttp import WSMsgType, web

from robot.host_client import RobotClient
from services.core.drive_defs import DriveDir
from services.net.ws_codec import (
    AprilTagHit,
    AprilTagsPacket,
    BatteryText,
    CalibStatus,
    ControlFrame,
    LidarPacket,
    MapDeltaPacket,
    MapFullPacket,
    MapHeader,
    PosePacket,
    Rejected,
    Scan3DPacket,
    SnapshotPacket,
    TextVector,
    VectorFrame,
    decode_incoming,
    encode_control,
    encode_vector,
)

HDR = MapHeader(7, 1234, 10.0, 20.0, 0.5, -100, -200, 50, 3, 2)
PACKETS = [
    PosePacket(3, 1000, 12.5, -4.0, 90.0),
    AprilTagsPacket(2, 1100, (AprilTagHit(5, 80.0, 60.0, -3.5, 1.0, 420.0),)),
    LidarPacket(4, 1200, 3, 0xF, 15, (1.0, 2.0, 3.0, 4.0), (5.0, 6.0, 7.0, 8.0)),
    Scan3DPacket(5, 1300, ((1.0, 2.0, 3.0), (4.0, 5.0, 6.0))),
    SnapshotPacket(6, 1400, 2, b"\xff\xd8jpegdata\xff\xd9"),
    MapFullPacket(HDR, bytes(range(6))),
    MapDeltaPacket(HDR, ((0, 1, 50), (2, 1, 100), (1, 0, 3), (2, 0, 9))),
]
TEXTS = [BatteryText(3.95).encode(), CalibStatus("running", "forward", 5).encode(),
         '{"calib_status":"idle"}', "not json at all"]


async def _scenario():
    got: list = []

    async def ws_handler(request):
        ws = web.WebSocketResponse()
        await ws.prepare(request)
        for p in PACKETS:
            await ws.send_bytes(p.pack())
        for t in TEXTS:
            await ws.send_str(t)
        await ws.send_bytes(b"\x01\x02\x03")
        async for msg in ws:
            got.append(msg.data if msg.type in (WSMsgType.TEXT, WSMsgType.BINARY) else None)
            if msg.type == WSMsgType.TEXT and msg.data == "bye":
                break
        return ws
    app = web.Application()
    app.router.add_get("/ws", ws_handler)
    runner = web.AppRunner(app)
    await runner.setup()
    site = web.TCPSite(runner, "127.0.0.1", 0)
    await site.start()
    port = site._server.sockets[0].getsockname()[1]
    try:
        async with RobotClient(f"ws://127.0.0.1:{port}/ws") as bot:
            await bot.next_packet(Rejected, 10)  # the last thing the server sends
            await bot.drive(0.5, -0.25, 1)
            await bot.vector(0.1, 0.2, 0.3)
            await bot.control(DriveDir.TURN_L, 0.7)
            await bot.camera(True, "apriltag")
            await bot.calibrate(cancel=True)
            await bot.motion_flags(True, True)
            await bot.servo(1, 90)
            await bot.buzzer(2000)
            await bot.led(255, 0, 10)
            await bot.stop()
            await bot.send_text("bye")
            for _ in range(100):
                if got and got[-1] == "bye":
                    break
                await asyncio.sleep(0.02)
            received = [r.packet for r in bot.packets]
    finally:
        await runner.cleanup()
    return received, got


def test_every_packet_kind_decodes_and_frames_are_the_uis():
    received, sent = asyncio.run(_scenario())
    assert received[:len(PACKETS)] == PACKETS
    texts = received[len(PACKETS):len(PACKETS) + len(TEXTS)]
    assert texts[0] == BatteryText(3.95)
    assert texts[1] == CalibStatus("running", "forward", 5)
    assert texts[2] == CalibStatus("idle")
    assert isinstance(texts[3], Rejected)
    assert isinstance(received[-1], Rejected)
    assert sent[0] == '{"log":0.5,"lat":-0.25,"rot":1}'
    assert sent[1] == encode_vector(1, 0.1, 0.2, 0.3)
    assert sent[2] == encode_control(2, 5, 0.7)
    assert sent[3:10] == ['{"camera":"on","cv":"apriltag"}', '{"cmd":"calibrate","cancel":true}',
                          '{"field_centric":true,"heading_hold_enabled":true}',
                          '{"servo1":90}', '{"buzzer":2000}', '{"led":{"r":255,"g":0,"b":10}}',
                          '{"log":0,"lat":0,"rot":0}']
    # and the robot's own decoder reads them as the commands meant
    assert isinstance(decode_incoming(sent[0]), TextVector)
    assert isinstance(decode_incoming(sent[1]), VectorFrame)
    c = decode_incoming(sent[2])
    assert isinstance(c, ControlFrame) and c.dir == DriveDir.TURN_L
