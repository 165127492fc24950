"""serve's /ws as AsyncWebSocket does it, over real sockets: the 8-client cap (a ninth connection
closes the oldest) and frame pieces (a fragment, a continuation and a frame split across TCP
segments get the firmware's treatment: only the first piece of a final frame is acted on)."""

from __future__ import annotations

import asyncio
import dataclasses
import socket

import pytest

from robot.host_client import RobotClient
from robot.testing import served, status, wait_until
from services.net.ws_codec import PosePacket
from tests.robot.test_serve_ws import _handshake, _masked, ws_url


@pytest.fixture(scope="module")
def srv():
    with served() as s:
        yield s


def ws_lines(srv, since: int = 0) -> list[str]:
    return srv.call(lambda: [x for x in srv.host.k.log[since:] if x.startswith("[WS]")])


def stats(srv):
    return srv.call(lambda: dataclasses.replace(srv.host.firmware().ws.stats))  # a copy


def test_a_ninth_client_closes_the_oldest(srv):
    mark = srv.call(lambda: len(srv.host.k.log))

    async def go():
        bots = [RobotClient(ws_url(srv)) for _ in range(9)]
        for b in bots[:8]:
            await b.connect()
        await bots[7].next_packet(PosePacket, 20)
        assert not bots[0].closed.is_set()
        await bots[8].connect()
        await asyncio.wait_for(bots[0].closed.wait(), 20)  # the robot closed the oldest
        await bots[8].next_packet(PosePacket, 20)  # the ninth is served
        await bots[1].next_packet(PosePacket, 20)  # and so are the other seven
        open_ = [not b.closed.is_set() for b in bots]
        for b in bots:
            await b.close()
        return open_
    open_ = asyncio.run(go())
    assert open_ == [False] + [True] * 8
    wait_until(lambda: status(srv)["robot_clients"] == [])
    lines = ws_lines(srv, mark)
    ids = [int(x.split("id=")[1].split()[0]) for x in lines if x.startswith("[WS] CONNECT")]
    assert len(ids) == 9 and ids == list(range(ids[0], ids[0] + 9))  # the library's counter
    ninth = next(i for i, x in enumerate(lines) if f"CONNECT id={ids[8]} " in x)
    assert lines[ninth].endswith("clients=9")
    # the oldest leaves first, after the close the ninth connection caused
    assert lines[ninth + 1].startswith(f"[WS] DISCONNECT id={ids[0]} ")
    assert lines[ninth + 1].endswith("clients=8")
    assert stats(srv).closed_oldest >= 1


def _inputs(srv) -> int:
    return srv.call(lambda: srv.host.inputs)


def _settle(srv, n: int) -> None:
    """Wait until the robot's async_tcp has handled the first ``n`` inputs of this socket."""
    assert wait_until(lambda: _inputs(srv) >= n), "the server did not post the piece"
    t = srv.call(lambda: srv.host.now_ns)
    assert wait_until(lambda: srv.call(lambda: srv.host.now_ns) > t + 20_000_000)


def test_only_the_first_piece_of_a_final_frame_acts(srv):
    s = _handshake(srv.ports["http"])
    s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    try:
        n0 = _inputs(srv)
        assert wait_until(lambda: _inputs(srv) >= n0)  # (the connect)
        before = stats(srv)

        # a text vector in a frame with FIN clear, then its continuation: both ignored
        first = _masked(1, b'{"log":0.9,')
        s.sendall(bytes([first[0] & 0x7F]) + first[1:])
        s.sendall(_masked(0, b'"lat":0,"rot":0}'))
        # a control frame split across two TCP segments: its first piece is 7 bytes (wrong
        # length: ignored), the second piece is not the first (skipped)
        ctl = _masked(2, b"\x42\x42" + b"\x00" * 4 + b"\x01" + b"\x00\x00\x00\x3f")
        n1 = _inputs(srv)
        s.sendall(ctl[:6 + 7])
        _settle(srv, n1 + 1)
        s.sendall(ctl[6 + 7:])
        # a text vector split across segments: the first piece is acted on, truncated
        txt = _masked(1, b'{"log":0.25,"lat":0,"rot":0}')
        n2 = _inputs(srv) + 1
        s.sendall(txt[:6 + 11])  # '{"log":0.25'
        _settle(srv, n2)
        s.sendall(txt[6 + 11:])
        _settle(srv, n2 + 1)
        after = stats(srv)
    finally:
        s.close()
    assert after.rx_control == before.rx_control  # the split control frame never drove
    assert after.rx_rejected == before.rx_rejected + 1  # its 7-byte first piece
    assert after.rx_vector == before.rx_vector + 1  # only the split text's first piece
    assert after.rx_ignored == before.rx_ignored + 4  # FIN clear, continuation, two 2nd pieces
    cmd = srv.call(lambda: srv.host.firmware().motion.get_last_vec_cmd())
    assert cmd == pytest.approx((0.25, 0.0, 0.0))
