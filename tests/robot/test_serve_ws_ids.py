"""serve: AsyncWebSocket's client ids belong to a boot: after the robot restarts (POST
/api/config) the first client is id=1 again (its own module: one live robot per process)."""

from __future__ import annotations

import asyncio

from robot.host_client import RobotClient
from robot.testing import post_form, served, status, url, wait_until
from services.net.ws_codec import PosePacket


def connect_once(srv) -> None:
    async def go():
        async with RobotClient(f"ws://127.0.0.1:{srv.ports['http']}/ws") as bot:
            await bot.next_packet(PosePacket, 30)
    asyncio.run(go())


def test_client_ids_restart_at_one_after_a_reboot():
    with served() as s:
        for _ in range(3):
            connect_once(s)
        boots = status(s)["boots"]
        r = post_form(url(s, "http", "/api/config"), {"arena_width_mm": "600"})
        assert r.status == 200
        assert wait_until(lambda: status(s)["boots"] == boots + 1), "no reboot"
        mark = s.call(lambda: len(s.host.k.log))
        assert wait_until(lambda: s.call(lambda: s.host.firmware() is not None
                                         and s.host.firmware().ws.started), tries=300)
        connect_once(s)
        connect_once(s)
        log = s.call(lambda: list(s.host.k.log))
    before = [x.split()[2] for x in log[:mark] if x.startswith("[WS] CONNECT")]
    after = [x.split()[2] for x in log[mark:] if x.startswith("[WS] CONNECT")]
    assert before == ["id=1", "id=2", "id=3"]
    assert after == ["id=1", "id=2"]
