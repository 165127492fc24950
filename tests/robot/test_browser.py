"""A real Chromium (Debian's, driven by playwright) against the served robot, with the project's
own test page (robot/testpage) speaking the UI protocol: it loads from the robot's LittleFS, the
WebSocket connects, pose packets arrive at the firmware's rate, held keys move the true pose,
the camera shows frames after {"camera":"on"}; reconnects and two pages at once; bugbot.local
mapped onto the emulator's ports as a user would point the firmware's UI at it."""

from __future__ import annotations

from pathlib import Path

import pytest

from robot.testing import served, status, truth, wait_until

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]
TESTPAGE = Path(__file__).resolve().parents[2] / "robot" / "testpage"

pytestmark = pytest.mark.skipif(not Path(CHROMIUM).exists(),
                                reason=f"{CHROMIUM} is absent (Debian's chromium package; "
                                "CI installs it)")


@pytest.fixture(scope="module")
def srv():
    with served(ui_dir=str(TESTPAGE)) as s:
        yield s


@pytest.fixture(scope="module")
def pw():
    from playwright.sync_api import sync_playwright
    with sync_playwright() as p:
        yield p


def launch(pw, extra=()):
    return pw.chromium.launch(executable_path=CHROMIUM, args=ARGS + list(extra), timeout=60000)


def serial(srv) -> list[str]:
    return srv.call(lambda: list(srv.host.k.log))


def test_page_drives_the_robot_and_shows_the_camera(srv, pw, tmp_path):
    browser = launch(pw)
    try:
        page = browser.new_page()
        page.set_default_timeout(30000)
        page.goto(f"http://127.0.0.1:{srv.ports['http']}/?cam={srv.ports['camera']}")
        page.wait_for_function("document.getElementById('wsStatus').textContent "
                               "=== 'WS: connected'")
        page.wait_for_function("window.stats.poses >= 6")
        times = page.evaluate("window.stats.poseTimes")
        gaps = [b - a for a, b in zip(times, times[1:], strict=False)]
        assert gaps and all(150 <= g <= 250 for g in gaps), gaps  # 5 Hz of robot time
        # held keys: ArrowUp drives forward while held, the page's 20 ms loop sends the vector
        before = truth(srv)
        page.keyboard.down("ArrowUp")
        page.wait_for_timeout(1500)
        page.keyboard.up("ArrowUp")
        page.wait_for_timeout(500)
        after = truth(srv)
        assert after["x_mm"] - before["x_mm"] > 30, (before, after)
        q = page.keyboard
        q.down("q")
        page.wait_for_timeout(1000)
        q.up("q")
        page.wait_for_timeout(400)
        turned = truth(srv)
        assert abs(turned["yaw_deg"] - after["yaw_deg"]) > 10, (after, turned)
        # camera frames after {"camera":"on"}
        page.click("#camOn")
        page.wait_for_function("document.getElementById('cam').naturalWidth === 160",
                               timeout=40000)
        assert page.evaluate("document.getElementById('cam').naturalHeight") == 120
        shot = tmp_path / "testpage.png"
        page.screenshot(path=str(shot))
        assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        # reload: the socket closes and a new client connects
        opens = len([line for line in serial(srv) if line.startswith("[WS] CONNECT")])
        page.reload()
        page.wait_for_function("window.stats.poses >= 2")
        assert len([line for line in serial(srv) if line.startswith("[WS] CONNECT")]) > opens
        # a second page at once: both get the broadcasts
        page2 = browser.new_page()
        page2.goto(f"http://127.0.0.1:{srv.ports['http']}/?cam={srv.ports['camera']}")
        page2.wait_for_function("window.stats.poses >= 2", timeout=30000)
        assert len(status(srv)["robot_clients"]) == 2
        page2.close()
        page.close()
    finally:
        browser.close()
    assert wait_until(lambda: status(srv)["robot_clients"] == [])
    assert status(srv)["ended"] is False


def test_bugbot_local_mapped_onto_the_emulator(srv, pw):
    """As a user points the firmware's own UI at the emulator: bugbot.local:80/81 mapped."""
    rules = (f"--host-resolver-rules=MAP bugbot.local:80 127.0.0.1:{srv.ports['http']}, "
             f"MAP bugbot.local:81 127.0.0.1:{srv.ports['camera']}")
    browser = launch(pw, [rules])
    try:
        page = browser.new_page()
        page.set_default_timeout(30000)
        page.goto("http://bugbot.local/")
        page.wait_for_function("window.stats.poses >= 2")
        assert page.evaluate("location.host") == "bugbot.local"
        cfg = page.evaluate("fetch('/api/config').then(r => r.json())")
        assert cfg["arena"]["width_mm"] == 555.0
        page.close()
    finally:
        browser.close()
