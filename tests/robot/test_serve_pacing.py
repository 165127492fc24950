"""Pacing and the bounded outbox, without sockets: virtual time follows a (fake) wall clock at
--speed, inputs arrive at their wall-clock virtual time, lag is reported and never silent; a
client whose 32-message queue overflows is closed, as ESPAsyncWebServer does."""

from __future__ import annotations

import asyncio

import pytest

from emu.net import Sent
from robot.pacing import LAG_REPORT_NS, MAX_LAG_NS, MAX_SLICE_NS, Pacer
from robot.serve import WS_QUEUE, LiveServer, _WsClient


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_virtual_time_follows_the_wall_clock_at_speed():
    c = Clock()
    p = Pacer(2.0, clock=c)
    p.start(5_000_000)
    assert p.target_ns() == 5_000_000
    c.t += 0.25
    assert p.target_ns() == 5_000_000 + 500_000_000  # 0.25 s wall at speed 2
    assert p.next_slice_ns(5_000_000) == 5_000_000 + MAX_SLICE_NS  # bounded slices
    assert p.arrival_ns(5_000_000) == 505_000_000  # an input arrives at the mapped time
    assert p.arrival_ns(600_000_000) == 600_000_000  # never before the robot's now
    c.t += 0.0000004
    assert p.target_ns() % 1000 == 0  # whole microseconds


def test_lag_is_reported_and_reanchoring_is_counted():
    c = Clock()
    p = Pacer(1.0, clock=c)
    p.start(0)
    c.t += LAG_REPORT_NS / 1e9 / 2
    assert p.lag_report(0) is None  # a little behind: shown in /status, no line
    assert abs(p.lag_ns(0) - LAG_REPORT_NS // 2) <= 1000
    c.t += 1.0
    line = p.lag_report(0)
    assert line is not None and "cannot keep up" in line and "--speed" in line
    assert p.reanchors == 1 and p.given_up_ns > MAX_LAG_NS
    assert p.lag_ns(0) == 0  # re-anchored to the robot's now
    with pytest.raises(ValueError, match="--speed"):
        Pacer(0.0)


def test_a_client_whose_queue_overflows_is_closed():
    srv = LiveServer.__new__(LiveServer)  # only the sink side is exercised
    closed: list[int] = []

    class WS:
        async def close(self, code: int, message: bytes) -> None:
            closed.append(code)

    async def go():
        srv.ws_clients = {}
        srv.overflow_closes = 0
        c = srv.ws_clients[7] = _WsClient(WS())
        for i in range(WS_QUEUE):
            srv.ws_sent(Sent(i, 7, b"x"))
        assert c.queue.qsize() == WS_QUEUE and not c.closing
        srv.ws_sent(Sent(99, 7, b"one too many"))
        await asyncio.sleep(0)
        return c
    c = asyncio.run(go())
    assert c.closing and closed == [1011] and srv.overflow_closes == 1
