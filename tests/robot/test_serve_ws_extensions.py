"""The served /ws negotiates no WebSocket extension, as AsyncWebSocket does none.

Chromium offers permessage-deflate on every connection; a server that accepts it gets
compressed payloads, which the firmware's frame handler (it sees the raw frame bytes) would
read as garbage. The test offers deflate like a browser and drives the robot with text vectors.
"""

from __future__ import annotations

import asyncio

import aiohttp

from robot.testing import served, truth


def test_deflate_offer_is_declined_and_text_vectors_still_drive():
    with served() as srv:
        async def drive() -> str | None:
            async with aiohttp.ClientSession() as session, session.ws_connect(
                    f"ws://127.0.0.1:{srv.ports['http']}/ws", compress=15) as ws:
                for _ in range(60):
                    await ws.send_str('{"log":0.6,"lat":0,"rot":0}')
                    await asyncio.sleep(0.02)
                await asyncio.sleep(0.3)
                return ws._response.headers.get("Sec-WebSocket-Extensions")

        before = truth(srv)
        extensions = asyncio.run(drive())
        after = truth(srv)
    assert extensions is None
    assert after["x_mm"] - before["x_mm"] > 30, (before, after)
