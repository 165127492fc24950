"""bugbot-emu serve, port 80 over real sockets: the firmware's routes, content types, status codes,
static files from the LittleFS image, and POST /api/config's save-and-reboot."""

from __future__ import annotations

import gzip

import pytest

from robot.http_routes import CONTENT_TYPES, content_type_for
from robot.testing import get, request, served, status, url


@pytest.fixture(scope="module")
def ui(tmp_path_factory):
    d = tmp_path_factory.mktemp("ui")
    (d / "index.html").write_text("<!DOCTYPE html><title>t</title>hello")
    (d / "js").mkdir()
    (d / "js" / "app.js").write_text("export const x = 1;\n")
    (d / "css").mkdir()
    (d / "css" / "styles.css").write_text("body{}")
    (d / "sub").mkdir()
    (d / "sub" / "index.html").write_text("sub index")
    (d / "data.json.gz").write_bytes(gzip.compress(b'{"a":1}'))
    return d


@pytest.fixture(scope="module")
def srv(ui):
    with served(ui_dir=str(ui)) as s:
        yield s


def test_api_config_is_the_firmwares_json(srv):
    r = get(url(srv, "http", "/api/config"))
    assert r.status == 200 and r.headers["Content-Type"].startswith("application/json")
    cfg = r.json()
    assert sorted(cfg) == ["arena", "motion", "storage", "system", "wifi"]
    assert cfg["arena"]["width_mm"] == 555.0 and cfg["wifi"]["ap_ssid"] == "bugbot_setup"
    assert "espnow_enabled" not in cfg["system"]
    assert cfg["storage"]["used_bytes"] > 0  # the UI files are in the LittleFS image


def test_static_files_and_content_types(srv):
    r = get(url(srv, "http", "/"))
    assert (r.status, r.body) == (200, b"<!DOCTYPE html><title>t</title>hello")
    assert r.headers["Content-Type"].startswith("text/html")
    js = get(url(srv, "http", "/js/app.js"))
    assert js.status == 200 and js.headers["Content-Type"].startswith("application/javascript")
    css = get(url(srv, "http", "/css/styles.css"))
    assert css.headers["Content-Type"].startswith("text/css")
    assert get(url(srv, "http", "/sub/")).body == b"sub index"
    gz = request("GET", url(srv, "http", "/data.json"), headers={"Accept-Encoding": "identity"})
    assert gz.status == 200 and gz.headers.get("Content-Encoding") == "gzip"
    assert gzip.decompress(gz.body) == b'{"a":1}'


def test_config_route_shadows_config_files_and_unknown_is_500(srv):
    form = get(url(srv, "http", "/config"))
    assert form.status == 200 and form.headers["Content-Type"].startswith("text/html")
    assert b"/api/config" in form.body
    assert get(url(srv, "http", "/config/wifi.cfg")).body == form.body  # the prefix route
    for path in ("/nothing", "/js/missing.js"):
        r = get(url(srv, "http", path))
        assert (r.status, r.body) == (500, b"")
    assert request("PUT", url(srv, "http", "/api/config"), b"x").status == 500
    assert request("DELETE", url(srv, "http", "/")).status == 500
    assert get(url(srv, "http", "/ws")).status == 500  # no Upgrade: not the WebSocket


def test_content_type_table():
    assert content_type_for("/a/b.js") == "application/javascript"
    assert content_type_for("/x.woff2") == "font/woff2"
    assert content_type_for("/README") == "text/plain"
    assert len({s for s, _ in CONTENT_TYPES}) == len(CONTENT_TYPES)


def test_odd_paths_answer_and_the_robot_keeps_running(srv):
    for path in ("/%00", "/index.html%00.js", "/" + "a" * 3000, "/../../../etc/passwd",
                 "/js/../index.html", "/%ff%fe"):
        r = request("GET", url(srv, "http", path))
        assert r.status in (200, 500), (path, r.status)
    assert get(url(srv, "http", "/index.html%00.js")).body.endswith(b"hello")  # C string
    assert get(url(srv, "http", "/../../../etc/passwd")).status == 500  # never above the FS
    assert status(srv)["ended"] is False and status(srv)["findings"] == []
