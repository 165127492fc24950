"""Helpers for tests and scripts that drive a served robot: start one, poll it, fetch from it.

``served(...)`` starts a :class:`robot.serve.LiveServer` on 127.0.0.1 with free ports (port 0)
on its own thread and stops it on exit; ``get``/``post`` are small blocking HTTP calls with
timeouts; ``wait_until`` polls a condition a bounded number of times.
"""

from __future__ import annotations

import contextlib
import json
import time
import urllib.error
import urllib.request
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

from robot.live_robot import RunConfig, default_scenario_text
from robot.serve import LiveServer, ServeOptions

BOOTED_MS = 4500  # the robot's servers and telemetry are up well before this


@dataclass(frozen=True)
class Reply:
    """A blocking HTTP reply."""

    status: int
    headers: dict[str, str]
    body: bytes

    def json(self) -> Any:
        return json.loads(self.body)


@contextlib.contextmanager
def served(fixes: tuple[str, ...] = ("h2", "h25"), *, ui_dir: str | None = None,
           record: str | None = None, speed: float = 1.0, fast_boot_ms: int = BOOTED_MS,
           seed: int | None = None, scenario_text: str | None = None) -> Iterator[LiveServer]:
    """A live robot on free 127.0.0.1 ports (debug port on), booted to ``fast_boot_ms``."""
    from robot.live_robot import ui_digest
    config = RunConfig(scenario_text or default_scenario_text(), seed=seed, fixes=fixes,
                       ui_dir=ui_dir, ui_digest=ui_digest(ui_dir) if ui_dir else None)
    opts = ServeOptions(http_port=0, camera_port=0, debug_port=0, speed=speed, record=record,
                        fast_boot_ns=fast_boot_ms * 1_000_000)
    srv = LiveServer(config, opts, log=lambda s: None)
    srv.start_in_thread()
    try:
        yield srv
    finally:
        srv.join()


def url(srv: LiveServer, port: str, path: str) -> str:
    """http://127.0.0.1:PORT/path for one of the server's ports (http, camera, debug)."""
    return f"http://127.0.0.1:{srv.ports[port]}{path}"


def request(method: str, u: str, body: bytes | None = None, timeout_s: float = 15.0,
            headers: dict[str, str] | None = None) -> Reply:
    """One blocking HTTP request; an HTTP error status is a Reply too (no redirects)."""
    class NoRedirect(urllib.request.HTTPRedirectHandler):
        def redirect_request(self, *a: Any, **k: Any) -> None:
            return None
    opener = urllib.request.build_opener(NoRedirect)
    req = urllib.request.Request(u, data=body, method=method, headers=headers or {})
    try:
        with opener.open(req, timeout=timeout_s) as r:
            return Reply(r.status, dict(r.headers.items()), r.read())
    except urllib.error.HTTPError as e:
        return Reply(e.code, dict(e.headers.items()), e.read())


def get(u: str, timeout_s: float = 15.0) -> Reply:
    return request("GET", u, timeout_s=timeout_s)


def try_get(u: str, timeout_s: float = 15.0) -> Reply | None:
    """GET, or None when the robot refused or dropped the connection (e.g. while rebooting)."""
    import http.client
    try:
        return get(u, timeout_s)
    except (OSError, http.client.HTTPException):
        return None


def post_form(u: str, fields: dict[str, str], timeout_s: float = 15.0) -> Reply:
    from urllib.parse import urlencode
    return request("POST", u, urlencode(fields).encode(), timeout_s,
                   {"Content-Type": "application/x-www-form-urlencoded"})


def wait_until(cond: Callable[[], Any], tries: int = 150, every_s: float = 0.1) -> Any:
    """Poll ``cond`` until it is truthy (at most ``tries`` times); returns its last value."""
    v = None
    for _ in range(tries):
        v = cond()
        if v:
            return v
        time.sleep(every_s)
    return v


def truth(srv: LiveServer) -> dict[str, float]:
    return get(url(srv, "debug", "/truth")).json()


def status(srv: LiveServer) -> dict[str, Any]:
    return get(url(srv, "debug", "/status")).json()
