"""Digests of what a robot run showed its hosts: Serial log, WebSocket packets, HTTP replies.

Live and replayed runs feed the same digests, so a replay proves it reproduced the session:
same event hash, same Serial lines at the same times, same packets to the same clients.
"""

from __future__ import annotations

import hashlib
from typing import Any

from emu.kernel import Kernel
from emu.net import Sent


def serial_digest(k: Kernel) -> str:
    """sha256 over every Serial line with its virtual time."""
    h = hashlib.sha256()
    for t, line in zip(k.log_times, k.log, strict=True):
        h.update(f"{t} {line}\n".encode("utf-8", "surrogateescape"))
    return h.hexdigest()


class OutputDigest:
    """Rolling sha256 digests of the packets sent and of the HTTP replies given."""

    def __init__(self) -> None:
        self._packets = hashlib.sha256()
        self._http = hashlib.sha256()
        self.n_packets = 0
        self.n_http = 0

    def packet(self, s: Sent) -> None:
        """A net listener: one frame the robot sent."""
        data = s.frame.encode("utf-8", "surrogateescape") if isinstance(s.frame, str) \
            else s.frame
        kind = b"T" if isinstance(s.frame, str) else b"B"
        self._packets.update(f"{s.t_ns} {s.client} ".encode() + kind
                             + len(data).to_bytes(4, "little") + data)
        self.n_packets += 1

    def http(self, what: str, req_id: int, status: int = 0, headers: Any = (),
             body: bytes = b"") -> None:
        """One HTTP reply, stream head, chunk or end (port 80 or 81)."""
        head = f"{what} {req_id} {status} {list(headers)!r} ".encode()
        self._http.update(head + len(body).to_bytes(4, "little") + body)
        self.n_http += 1

    def packets_sha256(self) -> str:
        return self._packets.hexdigest()

    def http_sha256(self) -> str:
        return self._http.hexdigest()
