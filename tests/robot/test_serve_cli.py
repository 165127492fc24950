"""``bugbot-emu serve`` as a process: prints the URLs, serves, stops cleanly on SIGINT with a
complete session file that replay-session reproduces; bad options are named."""

from __future__ import annotations

import asyncio
import os
import re
import signal
import subprocess
import sys
import threading
from pathlib import Path

from robot.cli import main
from robot.host_client import RobotClient
from robot.session import load_session
from services.net.ws_codec import PosePacket

ROOT = Path(__file__).resolve().parents[2]


def test_serve_process_sigint_complete_session(tmp_path):
    session = tmp_path / "s.session"
    trace = tmp_path / "live.bbtrace"
    cmd = [sys.executable, "-m", "robot.cli", "serve", "--http-port", "0", "--camera-port", "0",
           "--debug-port", "0", "--fast-boot-ms", "4500", "--fix", "h2", "--record",
           str(session), "--trace", str(trace)]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    p = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    lines: list[str] = []
    got_urls = threading.Event()

    def reader():
        assert p.stdout is not None
        for line in p.stdout:
            lines.append(line)
            if line.strip().startswith("debug"):
                got_urls.set()
    t = threading.Thread(target=reader, daemon=True)
    t.start()
    try:
        assert got_urls.wait(60), "".join(lines) + (p.stderr.read() if p.poll() else "")
        ws = next(m.group(0) for line in lines
                  if (m := re.search(r"ws://127\.0\.0\.1:\d+/ws", line)))

        async def drive():
            async with RobotClient(ws) as bot:
                await bot.next_packet(PosePacket, 20)
                for _ in range(5):
                    await bot.drive(0.4, 0.0, 0.0)
                    await asyncio.sleep(0.02)
                await bot.stop()
        asyncio.run(drive())
        p.send_signal(signal.SIGINT)
        assert p.wait(60) == 0
    finally:
        if p.poll() is None:
            p.kill()
            p.wait(10)
    t.join(10)
    out = "".join(lines)
    assert "BugBot emulator serving" in out and "http://127.0.0.1:" in out
    assert "session written to" in out and f"trace written to {trace}" in out
    assert trace.stat().st_size > 1000
    s = load_session(session)
    assert s.end is not None and s.end["inputs"] == len(s.inputs) >= 7
    # replayed by a process of its own too: the same code on disk as the live one
    r = subprocess.run([sys.executable, "-m", "robot.cli", "replay-session", str(session)],
                       cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "reproduces the live run exactly" in r.stdout, r.stdout


def test_bad_serve_options_are_named(tmp_path, capsys):
    for argv, needle in ((["--speed", "0"], "--speed"), (["--http-port", "70000"], "port"),
                         (["--ui", str(tmp_path / "nope")], "not a directory"),
                         (["--fix", "h99"], "unknown fix option"),
                         (["--profile", "x"], "unknown --profile")):
        try:
            rc = main(["serve", *argv])
        except SystemExit as e:  # argparse's own errors
            rc = e.code
        assert rc == 2, argv
        assert needle in capsys.readouterr().err, argv
