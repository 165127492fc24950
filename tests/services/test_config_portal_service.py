"""ConfigPortalService in virtual time: GET /api/config, a POST whose save fails (500, config
unchanged, no reboot), a POST that saves all four files and reboots 1200 ms after its reply via
the cfg_reboot task, and the next boot running the saved values; ESP-NOW mode serves nothing;
H14 (a POST during the serial shell's save loses its change) and its fix h14."""

from __future__ import annotations

import dataclasses
import json
from typing import Any

import pytest

from emu.arduino import feed_serial
from emu.hooks import Monitor
from robot.assembly import build_robot
from robot.http_routes import HttpReply, Port80
from robot.live_net import HttpRequest, LiveNet
from services.config.config_portal_service import POST_OK_JSON
from services.fixes import FirmwareFixes
from world.scenario import default_scenario

FAIL_MS, POST_MS, END_MS = 3000.0, 3500.0, 6500.0
FORM = b"telemetry_rate_hz=10&ap_ssid=emu_ap&ap_password=short&arena_width_mm=50&sta_ssid="


class Tasks(Monitor):
    def __init__(self) -> None:
        self.created: list[Any] = []

    def task_create(self, t_ns: int, task: Any, parent: Any) -> None:
        self.created.append((t_ns, task))


class Portal:
    """A robot whose port 80 is served (as `serve` does), with the replies and their times."""

    def __init__(self, fs_root: Any = None, duration_ms: float = END_MS,
                 fixes: FirmwareFixes | None = None) -> None:
        self.tasks = Tasks()
        sc = dataclasses.replace(default_scenario(), timeline=(), duration_ms=duration_ms)
        kw = {} if fs_root is None else {"fs_root": fs_root}
        self.robot = build_robot(sc, profile="shipped", monitors=[self.tasks], fixes=fixes, **kw)
        k = self.k = self.robot.kernel
        self.replies: dict[int, tuple[float, HttpReply]] = {}
        self.refused: list[int] = []
        port = Port80(lambda: self.robot.app.firmware, self._reply)
        net = LiveNet(k, port.handle)
        net.on_refused = lambda kind, client, data: self.refused.append(data.req_id)
        k.hw["net"] = self.robot.net = net

    def _reply(self, req_id: int, reply: HttpReply) -> None:
        self.replies[req_id] = (self.k.now_ns / 1e6, reply)

    def request(self, req_id: int, at_ms: float, method: str, path: str, body: bytes = b"") -> None:
        self.robot.net.post_at(int(at_ms * 1e6), "http", req_id,
                               HttpRequest(req_id, method, path, body,
                                           "application/x-www-form-urlencoded"))

    def lines(self) -> list[tuple[float, str]]:
        return [(t / 1e6, s) for t, s in zip(self.k.log_times, self.k.log, strict=True)]


@pytest.fixture(scope="module")
def portal() -> Portal:
    p = Portal()
    p.request(1, 2900.0, "GET", "/api/config")
    p.request(2, FAIL_MS, "POST", "/api/config", FORM)
    p.request(3, POST_MS, "POST", "/api/config", FORM)
    p.request(4, POST_MS + 600, "GET", "/config/anything")
    p.robot.run(until_ms=FAIL_MS - 50)
    fw = p.robot.app.firmware
    fw.fs.faults.fail_open_write.add("/config/system.cfg")  # the first POST's save fails
    p.robot.run(until_ms=FAIL_MS + 100)
    fw.fs.faults.fail_open_write.clear()
    p.robot.run(until_ms=END_MS)
    yield p
    p.robot.close()


def test_get_api_config(portal: Portal) -> None:
    t, r = portal.replies[1]
    assert r.status == 200 and ("Content-Type", "application/json") in r.headers
    cfg = json.loads(r.body)
    assert cfg["system"]["telemetry_rate_hz"] == 5 and cfg["wifi"]["ap_password"] == "bugbot123"
    assert "espnow_enabled" not in cfg["system"] and cfg["storage"]["total_bytes"] > 0


def test_failed_save_is_500_and_keeps_the_config(portal: Portal) -> None:
    t, r = portal.replies[2]
    assert r.status == 500 and ("Content-Type", "text/plain") in r.headers
    assert FAIL_MS <= t < FAIL_MS + 100
    reboots = [task for _, task in portal.tasks.created if task.name == "cfg_reboot"]
    assert len(reboots) == 1  # only the second POST


def test_post_saves_replies_then_reboots_after_1200_ms(portal: Portal) -> None:
    t, r = portal.replies[3]
    assert r.status == 200 and r.body == POST_OK_JSON.encode()
    assert POST_MS <= t < POST_MS + 400  # after four file writes (flash stalls, H22c)
    made = [(tc / 1e6, task) for tc, task in portal.tasks.created if task.name == "cfg_reboot"]
    assert len(made) == 1
    t_made, task = made[0]
    assert task.base_prio == 1 and task.affinity is None  # no core pin (xTaskCreate)
    log = portal.lines()
    boot2 = [tl for tl, s in log if s == "[BugBot] setup()"]
    assert len(boot2) == 2 and boot2[1] - 200 == pytest.approx(t_made + 1200, abs=5)
    saved = [tl for tl, s in log if s == "[CONFIG] Saved all config files to LittleFS"]
    assert len(saved) == 1 and POST_MS <= saved[0] <= t


def test_the_next_boot_runs_the_saved_values(portal: Portal) -> None:
    after = [s for tl, s in portal.lines() if tl > POST_MS + 1000]
    assert "[CONFIG] system bootDelay=300 logToSd=0 telemetry=10 ui=10" in after
    assert "[WiFi] AP: SSID='emu_ap'" in after
    text = (portal.robot.fs_root / "config" / "arena.cfg").read_text()
    assert "width_mm=100.0" in text  # the portal raised 50 to 100
    wifi = (portal.robot.fs_root / "config" / "wifi.cfg").read_text()
    assert "ap_password=bugbot123" in wifi  # shorter than 8: replaced
    t4, r4 = portal.replies[4]  # before the reboot: the page, by prefix match
    assert r4.status == 200 and ("Content-Type", "text/html") in r4.headers


def test_espnow_mode_serves_no_portal(tmp_path: Any) -> None:
    from tests.services.test_espnow_service import provisioned_fs
    p = Portal(fs_root=provisioned_fs(tmp_path), duration_ms=3000.0)
    try:
        p.request(1, 2500.0, "GET", "/api/config")
        p.robot.run(until_ms=3000.0)
        assert p.refused == [1] and not p.replies
        assert not p.robot.app.firmware.portal.attached()
    finally:
        p.robot.close()


@pytest.mark.parametrize("fix", [False, True])
def test_post_during_a_serial_save_h14(fix: bool) -> None:
    """The shell sets boot_delay_ms and saves (loopTask); 20 ms later a POST sets
    telemetry_rate_hz (async_tcp preempts between the shell's file writes). Faithful: the
    portal saves and answers first, then the shell's older copy overwrites system.cfg, so the
    next boot runs telemetry 5 although the portal said "saved"; fix h14: both changes stay."""
    p = Portal(duration_ms=6000.0, fixes=FirmwareFixes(h14=fix))
    try:
        feed_serial(p.k, "boot_delay_ms=250\n", at_ms=3000.0)
        p.request(1, 3020.0, "POST", "/api/config",
                  b"telemetry_rate_hz=10&ap_ssid=bugbot_setup&ap_password=bugbot123")
        p.robot.run(until_ms=6000.0)
        assert p.replies[1][1].body == POST_OK_JSON.encode()
        system = (p.robot.fs_root / "config" / "system.cfg").read_text()
        after = [s for t, s in p.lines() if t > 4000]
        assert "boot_delay_ms=250" in system
        if fix:
            assert "telemetry_rate_hz=10" in system
            assert "[CONFIG] system bootDelay=250 logToSd=0 telemetry=10 ui=10" in after
        else:
            assert "telemetry_rate_hz=5" in system  # the portal's saved change is lost
            assert "[CONFIG] system bootDelay=250 logToSd=0 telemetry=5 ui=10" in after
    finally:
        p.robot.close()
