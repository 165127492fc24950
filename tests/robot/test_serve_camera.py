"""bugbot-emu serve, port 81 over real sockets: CameraAPI's routes, headers, the exact multipart
stream, nothing while the camera task is suspended, frames after {"camera":"on"}."""

from __future__ import annotations

import asyncio
import re
import socket

import pytest

from robot.host_client import RobotClient
from robot.testing import request, served, status, url, wait_until
from services.camera_api import BOUNDARY, CORS_HEADERS

PART = re.compile(rb"Content-Type: image/jpeg\r\nContent-Length: (\d+)\r\n\r\n")


@pytest.fixture(scope="module")
def srv():
    with served() as s:
        yield s


def _raw_get(port: int, path: str, want: int, timeout_s: float = 20.0) -> bytes:
    """Read at least ``want`` bytes of a raw HTTP/1.1 response (headers and chunked body)."""
    with socket.create_connection(("127.0.0.1", port), timeout=timeout_s) as c:
        c.sendall(f"GET {path} HTTP/1.1\r\nHost: bugbot.local\r\n\r\n".encode())
        data = b""
        for _ in range(10000):
            if len(data) >= want:
                break
            piece = c.recv(65536)
            if not piece:
                break
            data += piece
        return data


def test_options_cors_404_405(srv):
    for path in ("/mjpeg", "/camera.jpg?_=123"):
        r = request("OPTIONS", url(srv, "camera", path))
        assert r.status == 204
        for k, v in CORS_HEADERS:
            assert r.headers[k] == v
    assert request("GET", url(srv, "camera", "/capture")).status == 404
    assert request("GET", url(srv, "camera", "/stream")).status == 404
    assert request("POST", url(srv, "camera", "/mjpeg"), b"").status == 405


def test_camera_suspended_then_on(srv):
    # suspended at boot: /camera.jpg waits for a frame (4 s of virtual time) and answers 500
    r = request("GET", url(srv, "camera", "/camera.jpg"), timeout_s=40)
    assert r.status == 500 and r.headers["Access-Control-Allow-Origin"] == "*"

    # /mjpeg while suspended: the first boundary, then nothing (the loop polls for a frame)
    with socket.create_connection(("127.0.0.1", srv.ports["camera"]), timeout=2) as c:
        c.sendall(b"GET /mjpeg HTTP/1.1\r\nHost: x\r\n\r\n")
        got = b""
        try:
            for _ in range(100):
                piece = c.recv(65536)
                if not piece:
                    break
                got += piece
        except TimeoutError:
            pass
    assert got.startswith(b"HTTP/1.1 200") and b"image/jpeg" not in got.partition(b"\r\n\r\n")[2]
    # (the stream blocks port 81 until the camera runs and its first send fails: as the robot)

    async def camera_on():
        async with RobotClient(f"ws://127.0.0.1:{srv.ports['http']}/ws") as bot:
            await bot.camera(True)
            await asyncio.sleep(0.3)
    asyncio.run(camera_on())
    def jpeg():
        rr = request("GET", url(srv, "camera", "/camera.jpg?_=1"), timeout_s=40)
        return rr if rr.status == 200 else None
    r = wait_until(jpeg, tries=20)
    assert r is not None, "no JPEG after camera on"
    assert r.headers["Content-Type"] == "image/jpeg" and r.body[:2] == b"\xff\xd8"
    assert r.headers["Cache-Control"] == "no-cache, no-store, must-revalidate"
    assert int(r.headers["Content-Length"]) == len(r.body)

    # the stream: exact content type, chunked, first boundary then parts as CameraAPI.cpp
    data = _raw_get(srv.ports["camera"], "/mjpeg?sid=1", 6000)
    head, _, body = data.partition(b"\r\n\r\n")
    assert head.startswith(b"HTTP/1.1 200")
    assert f"Content-Type: multipart/x-mixed-replace;boundary={BOUNDARY}".encode() in head
    assert b"Transfer-Encoding: chunked" in head and b"Access-Control-Allow-Origin: *" in head
    # de-chunk
    raw, rest = b"", body
    while rest:
        size_line, sep, rest = rest.partition(b"\r\n")
        if not sep:
            break
        n = int(size_line, 16)
        if len(rest) < n + 2:
            break
        raw += rest[:n]
        rest = rest[n + 2:]
    b = f"--{BOUNDARY}\r\n".encode()
    assert raw.startswith(b)
    parts = list(PART.finditer(raw))
    assert len(parts) >= 2, raw[:200]
    for m in parts[:-1]:
        n = int(m.group(1))
        jpg = raw[m.end():m.end() + n]
        assert jpg[:2] == b"\xff\xd8"
        assert raw[m.end() + n:m.end() + n + len(b) + 2] == b"\r\n" + b
    # the stream's client left: the server task is free again for the next request
    r = wait_until(jpeg, tries=20)
    assert r is not None and r.status == 200
    assert status(srv)["ended"] is False
