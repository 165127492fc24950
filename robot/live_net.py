"""The robot's network endpoint for live hosts: port-80 HTTP events in async_tcp, reboots, refusals.

``LiveNet`` is ``emu.net.NetEndpoint`` plus what real sockets need: an ``http`` event kind that
the firmware's port-80 routes (``robot.http_routes``) handle in the same ``async_tcp`` task as
the WebSocket events; a connection the chip cannot accept (no server in this boot) is refused
through ``on_refused``; after a reboot the old boot's clients are gone, so their late events are
dropped, as the TCP stack of a restarted chip would. A frame piece a live host posts as a dict
(final, opcode, index, len, body: a frame split across TCP segments, a fragment or a
continuation) reaches WebWS as a ``WsPiece``. When the firmware closes a client (the 9th
connection closes the oldest) ``on_close`` closes its socket; the socket's end comes back as the
client's disconnect, as the host's answer to the close does on the robot.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from emu.kernel import Kernel
from emu.net import NetEndpoint
from services.net.web_ws import WsPiece

INBOX_KEEP = 2000  # entries of inbox_log kept (a live session posts inputs for hours)
#: event kinds a live host posts to async_tcp (the base kinds plus port-80 HTTP requests)
LIVE_KINDS = ("connect", "disconnect", "data", "http")


@dataclass(frozen=True)
class HttpRequest:
    """A port-80 request as ESPAsyncWebServer hands it to a handler."""

    req_id: int
    method: str
    path: str
    body: bytes = b""
    content_type: str = ""

    def __len__(self) -> int:
        return len(self.body)


class LiveNet(NetEndpoint):
    """NetEndpoint with HTTP events, refusals and per-boot clients (``k.hw["net"]``)."""

    def __init__(self, k: Kernel, http_handler: Callable[[HttpRequest], None]) -> None:
        super().__init__(k)
        self.http_handler = http_handler
        self.on_refused: Callable[[str, int, Any], None] | None = None
        self.on_reboot: Callable[[int], None] | None = None
        self.on_close: Callable[[int], None] | None = None
        self.boot_of: dict[int, int] = {}
        self.stale_dropped = 0

    def post_at(self, at_ns: int, kind: str, client: int, data: Any) -> None:
        """A host event arrives at virtual time ``at_ns`` (integer ns, not before now)."""
        if kind not in LIVE_KINDS:
            raise ValueError(f"unknown host event kind {kind!r}; known: {', '.join(LIVE_KINDS)}")
        if kind == "data" and isinstance(data, dict):
            data = WsPiece.from_host(data)  # a bad piece is named now, not inside the run
        self.k.call_at(int(at_ns), self._arrive, kind, client, data, waker=True)

    def _arrive(self, kind: str, client: int, data: Any) -> None:
        k = self.k
        up = self._queue is not None and self._boot == k.boot_count
        if kind in ("connect", "http"):
            if not up:
                self.dropped += 1
                if self.on_refused is not None:
                    self.on_refused(kind, client, data)
                return
            if kind == "connect":
                self.boot_of[client] = k.boot_count
        elif self.boot_of.get(client) != k.boot_count:
            self.stale_dropped += 1  # a client of an earlier boot: its connection died
            return
        super()._arrive(kind, client, data)
        if len(self.inbox_log) > 2 * INBOX_KEEP:
            del self.inbox_log[:-INBOX_KEEP]
        if kind == "disconnect":
            self.boot_of.pop(client, None)

    def close_client(self, client: int) -> None:
        """The firmware closes ``client``: nothing more is sent to it and its socket is closed;
        its disconnect comes from the host when the socket has ended (a recorded input)."""
        if client in self.clients:
            self.clients.discard(client)
            if self.on_close is not None:
                self.on_close(client)

    def start_server(self, handler: Callable[[str, int, Any], None]) -> None:
        """The firmware starts its port-80 server: route HTTP events to the port's handlers."""
        new_boot = self._boot != self.k.boot_count

        def dispatch(kind: str, client: int, data: Any) -> None:
            if kind == "http":
                self.http_handler(data)
            else:
                handler(kind, client, data)
        if new_boot and self._boot >= 0:
            self.clients.clear()  # the chip restarted: every earlier connection is gone
            if self.on_reboot is not None:
                self.on_reboot(self.k.boot_count)
        super().start_server(dispatch)
