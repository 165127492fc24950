"""The firmware's port-80 HTTP routes, run in the emulated ``async_tcp`` task (host-servers.md).

First match wins, in the firmware's order (WebServer.cpp:149-157, protocol-ws.md section 3):
GET ``/config`` (and ``/config/...``) the settings form; GET ``/api/config`` the running config
as JSON (ConfigPortalService.cpp:229-231); POST ``/api/config`` the form-urlencoded save: all
four files rewritten, 200 JSON and the ``cfg_reboot`` task restarting the chip 1200 ms later, or
500 text/plain when the save fails (:233-297, :215-220), each handled by the boot's
ConfigPortalService (services/config/config_portal_service.py); GET of a LittleFS file (``/`` and a
trailing ``/`` give ``index.html``, a ``.gz`` sibling is served gzip-encoded) with
ESPAsyncWebServer's content type; GET ``/`` without ``index.html``: 302 to ``/config``;
anything else 500 with an empty body (no not-found handler is installed).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any
from urllib.parse import parse_qsl, unquote

from robot.live_net import HttpRequest

#: ESPAsyncWebServer's file content types by suffix, first match wins; anything else text/plain
CONTENT_TYPES: tuple[tuple[str, str], ...] = (
    (".html", "text/html"), (".htm", "text/html"), (".css", "text/css"),
    (".json", "application/json"), (".js", "application/javascript"), (".png", "image/png"),
    (".gif", "image/gif"), (".jpg", "image/jpeg"), (".ico", "image/x-icon"),
    (".svg", "image/svg+xml"), (".eot", "font/eot"), (".woff", "font/woff"),
    (".woff2", "font/woff2"), (".ttf", "font/ttf"), (".xml", "text/xml"),
    (".pdf", "application/pdf"), (".zip", "application/zip"), (".gz", "application/x-gzip"),
)
DEFAULT_CONTENT_TYPE = "text/plain"
DEFAULT_FILE = "index.html"

#: the settings form GET /config returns. The firmware's own HTML is not in the spec, so this is
#: the emulator's own minimal form: it posts the same fields to /api/config, url-encoded.
CONFIG_FORM = """<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>BugBot config</title></head>
<body><h1>BugBot config</h1>
<form id="f"><div id="fields">loading...</div><button type="submit">Save and reboot</button></form>
<pre id="out"></pre>
<script>
const names = {arena: {width_mm: "arena_width_mm", height_mm: "arena_height_mm",
  tag_center_from_corner_mm: "arena_tag_center_mm", tag_size_mm: "arena_tag_size_mm"}};
fetch("/api/config").then(r => r.json()).then(cfg => {
  const box = document.getElementById("fields"); box.textContent = "";
  for (const sec of ["wifi", "motion", "system", "arena"]) {
    const h = document.createElement("h2"); h.textContent = sec; box.appendChild(h);
    for (const [k, v] of Object.entries(cfg[sec])) {
      const name = (names[sec] || {})[k] || k;
      const l = document.createElement("label"); l.textContent = name + " ";
      const i = document.createElement("input"); i.name = name;
      if (typeof v === "boolean") { i.type = "checkbox"; i.checked = v; i.value = "1"; }
      else { i.value = v; }
      l.appendChild(i); box.appendChild(l); box.appendChild(document.createElement("br"));
    }
  }
});
document.getElementById("f").addEventListener("submit", e => {
  e.preventDefault();
  const body = new URLSearchParams(new FormData(e.target));
  fetch("/api/config", {method: "POST", body}).then(r => r.text())
    .then(t => { document.getElementById("out").textContent = t; });
});
</script></body></html>
"""


@dataclass(frozen=True)
class HttpReply:
    """A whole port-80 response: status, headers, body."""

    status: int
    headers: tuple[tuple[str, str], ...] = ()
    body: bytes = b""


def content_type_for(path: str) -> str:
    """ESPAsyncWebServer's content type of a file path (the table above)."""
    for suffix, ctype in CONTENT_TYPES:
        if path.endswith(suffix):
            return ctype
    return DEFAULT_CONTENT_TYPE


def _form_params(body: bytes) -> dict[str, str]:
    """request->getParam(name, true): the first value of each url-encoded body field."""
    params: dict[str, str] = {}
    for k, v in parse_qsl(body.decode("utf-8", "surrogateescape"), keep_blank_values=True):
        params.setdefault(k, v)
    return params


def _reply(r: tuple[int, str, str]) -> HttpReply:
    status, ctype, body = r
    return HttpReply(status, (("Content-Type", ctype),), body.encode())


def _static(fw: Any, path: str) -> HttpReply | None:
    fs = fw.fs
    path = path.split("\0", 1)[0]  # a C string: a decoded %00 ends the path
    if path.endswith("/"):
        path += DEFAULT_FILE
    for name, extra in ((path, ()), (path + ".gz", (("Content-Encoding", "gzip"),))):
        try:
            if not (fs.exists(name) and fs.host_path(name).is_file()):
                continue
        except (OSError, ValueError):  # a name the host cannot hold (too long): no such file
            return None
        data = fs.read_bytes(name)
        if data is not None:
            return HttpReply(200, (("Content-Type", content_type_for(path)),) + extra, data)
    return None


def route(fw: Any, req: HttpRequest) -> HttpReply:
    """The response the firmware's handlers give ``req`` (called in async_tcp)."""
    path = unquote(req.path.split("?", 1)[0]) or "/"
    get = req.method == "GET"
    portal = getattr(fw, "portal", None)  # ConfigPortalService: its routes come first
    if portal is not None and portal.attached():
        if get and (path == "/config" or path.startswith("/config/")):
            return _reply(portal.handle_page(CONFIG_FORM))
        if path == "/api/config" and get:
            return _reply(portal.handle_get())
        if path == "/api/config" and req.method == "POST":
            return _reply(portal.handle_post(_form_params(req.body)))
    if get:
        reply = _static(fw, path)
        if reply is not None:
            return reply
        if path == "/":
            return HttpReply(302, (("Location", "/config"),))
    return HttpReply(500)


class Port80:
    """The async_tcp side of port 80's HTTP: route each request, hand the reply back."""

    def __init__(self, firmware: Callable[[], Any], respond: Callable[[int, HttpReply], None]):
        self.firmware = firmware
        self.respond = respond
        self.served = 0

    def handle(self, req: HttpRequest) -> None:
        """One request event in async_tcp."""
        fw = self.firmware()
        reply = HttpReply(500) if fw is None else route(fw, req)
        self.served += 1
        self.respond(req.req_id, reply)
