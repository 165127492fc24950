"""Sessions: a scripted live session over real sockets (WebSocket, port-80 HTTP, port-81 camera)
is recorded and replayed offline bit for bit: same event hash, Serial log, packets and replies."""

from __future__ import annotations

import asyncio
import json
import socket

import pytest

from robot.cli import main
from robot.host_client import RobotClient
from robot.session import COMPARED, code_digest, load_session, replay_session
from robot.testing import get, request, served, url
from services.net.ws_codec import PosePacket


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    d = tmp_path_factory.mktemp("session")
    ui = d / "ui"
    ui.mkdir()
    (ui / "index.html").write_text("<p>ui</p>")
    path = d / "live.session"
    with served(ui_dir=str(ui), record=str(path)) as srv:
        port = srv.ports["http"]

        async def script():
            async with RobotClient(f"ws://127.0.0.1:{port}/ws") as a:
                await a.next_packet(PosePacket, 20)
                await a.camera(True)
                b = RobotClient(f"ws://127.0.0.1:{port}/ws")
                await b.connect()
                for i in range(15):
                    await a.drive(0.5, 0.0, 0.2 if i % 2 else 0.0)
                    await b.vector(0.0, 0.3, 0.0)
                    await asyncio.sleep(0.02)
                await b.close()
                await a.stop()
                await a.next_packet(PosePacket, 20)
        asyncio.run(script())
        assert get(url(srv, "http", "/api/config")).status == 200
        assert get(url(srv, "http", "/")).body == b"<p>ui</p>"
        assert get(url(srv, "http", "/nope")).status == 500
        r = request("GET", url(srv, "camera", "/camera.jpg"), timeout_s=40)
        assert r.status == 200
        with socket.create_connection(("127.0.0.1", srv.ports["camera"]), timeout=20) as c:
            c.sendall(b"GET /mjpeg HTTP/1.1\r\nHost: x\r\n\r\n")
            got = b""
            while got.count(b"Content-Length") < 2:
                got += c.recv(65536)
        live = srv.join()
    return path, ui, live


def test_replay_reproduces_the_live_session_exactly(recorded):
    path, ui, live = recorded
    s = load_session(path)
    assert s.end == live and s.code == code_digest()
    kinds = {i.kind for i in s.inputs}
    assert {"connect", "data", "disconnect", "http", "cam_open", "cam_close"} <= kinds
    assert live["packets"] >= 2 and live["http_events"] > 5
    res = replay_session(s)
    assert res.matches, res.mismatches
    for k in COMPARED:
        assert res.results[k] == live[k]


def test_replay_session_cli_and_a_tampered_session(recorded, tmp_path, capsys):
    path, ui, live = recorded
    out = tmp_path / "summary.json"
    assert main(["replay-session", str(path), "--summary-json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "reproduces the live run exactly" in text
    summary = json.loads(out.read_text())
    assert summary["matches"] is True and summary["results"]["event_hash"] == live["event_hash"]
    # the drive frames say "stand still" instead: the replay no longer matches, and says where
    text = path.read_text()
    assert text.count('\\"log\\":0.5') >= 10
    bad = tmp_path / "tampered.session"
    bad.write_text(text.replace('\\"log\\":0.5', '\\"log\\":0'))
    assert main(["replay-session", str(bad)]) == 1
    assert "MISMATCH " in capsys.readouterr().out


def test_bad_session_files_are_named(tmp_path, capsys):
    cases = {
        "empty": "",
        "notjson": "{]\n{}\n",
        "format": '{"format":"other"}\n',
        "kind": '{"format":"bugbot-session","version":1,"config":{"scenario_text":""}}\n'
                '{"input":{"posted_ns":0,"at_ns":0,"kind":"poke","client":1}}\n{}\n',
    }
    for name, text in cases.items():
        p = tmp_path / name
        p.write_text(text)
        assert main(["replay-session", str(p)]) == 2, name
        err = capsys.readouterr().err
        assert "bugbot-emu: error:" in err and str(p) in err, (name, err)
    assert main(["replay-session", str(tmp_path / "missing")]) == 2
    assert "cannot read the session" in capsys.readouterr().err


@pytest.mark.slow
def test_soak_a_minute_of_live_driving_replays_exactly(tmp_path):
    """60 s of wall time: a client driving at the UI's 20 ms rate, camera on with a stream open,
    config fetched now and then; the replay reproduces it."""
    path = tmp_path / "soak.session"
    with served(record=str(path)) as srv:
        port = srv.ports["http"]

        async def script():
            async with RobotClient(f"ws://127.0.0.1:{port}/ws") as a:
                await a.camera(True)
                loop = asyncio.get_running_loop()
                end = loop.time() + 60
                i = 0
                while loop.time() < end:
                    i += 1
                    await a.drive(0.4 if (i // 100) % 2 else -0.4, 0.0, 0.3 * ((i // 50) % 2))
                    await asyncio.sleep(0.02)
                await a.stop()
                return a.counts
        counts = asyncio.run(script())
        assert counts.get("PosePacket", 0) > 100
        live = srv.join()
    res = replay_session(load_session(path))
    assert res.matches, res.mismatches
    assert res.results["event_hash"] == live["event_hash"]
