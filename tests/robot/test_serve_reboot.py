"""bugbot-emu serve: POST /api/config over a real socket saves all four files and reboots the
robot 1200 ms later; the new boot serves the saved values (its own module: one live robot runs
at a time in a process)."""

from __future__ import annotations

import json

from robot.testing import get, post_form, served, status, try_get, url, wait_until
from services.config.config_portal_service import POST_OK_JSON


def test_root_without_index_redirects_to_config_and_post_saves_and_reboots(tmp_path):
    with served() as s:
        r = get(url(s, "http", "/"))
        assert r.status == 302 and r.headers["Location"] == "/config"
        before = status(s)["boots"]
        r = post_form(url(s, "http", "/api/config"),
                      {"arena_width_mm": "50", "hostname": "", "ap_password": "short"})
        assert r.status == 200 and r.body == POST_OK_JSON.encode()
        assert wait_until(lambda: status(s)["boots"] == before + 1), "no reboot after the POST"
        # the new boot reads the saved files: width raised to 100, hostname and password fixed
        def cfg():
            rr = try_get(url(s, "http", "/api/config"), timeout_s=30)
            return rr.json() if rr is not None and rr.status == 200 else None
        c = wait_until(cfg)
        assert c is not None
        assert c["arena"]["width_mm"] == 100.0
        assert c["wifi"]["hostname"] == "bugbot" and c["wifi"]["ap_password"] == "bugbot123"
        log = s.call(lambda: list(s.host.k.log))
        assert "[CONFIG] Saved all config files to LittleFS" in log
        assert any(line.startswith("rst:0xc (RTC_SW_CPU_RST)") for line in log)
    assert json.loads(POST_OK_JSON)["rebooting"] is True
