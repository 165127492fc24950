"""What AsyncWebSocket sees of a client's bytes: frame pieces per received TCP segment.

aiohttp reassembles fragmented messages and waits for a whole frame; the firmware's library
does neither: it raises WS_EVT_DATA for each piece of a frame as its TCP segments arrive, with
the frame's FIN bit, its opcode (0 for a continuation), the piece's offset and the frame's
length (``AwsFrameInfo``). :class:`FrameTap` parses the raw bytes of a socket, chunk by chunk
as they were received, into those pieces, unmasked; control frames (ping, pong, close) are
left to the transport, as the library answers them itself. :func:`host_event` turns a piece
into what the live server posts: a whole unfragmented frame as ``str`` (text) or ``bytes``
(binary), anything else as a dict the firmware port reads as a ``WsPiece``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

CONTROL_OPCODES = frozenset({8, 9, 10})


@dataclass(frozen=True)
class Piece:
    """One piece of a data frame: FIN, opcode, offset, frame length and the unmasked bytes."""

    final: bool
    opcode: int
    index: int
    length: int
    data: bytes

    @property
    def whole(self) -> bool:
        """A complete unfragmented text or binary frame in one piece."""
        return (self.final and self.index == 0 and len(self.data) == self.length
                and self.opcode in (1, 2))


class FrameTap:
    """Incremental parser of a client's WebSocket byte stream into data-frame pieces."""

    def __init__(self) -> None:
        self._head = b""
        self._left = 0  # payload bytes of the current frame still to come
        self._frame: tuple[bool, int, int, bytes] | None = None  # fin, opcode, length, mask
        self._index = 0

    @staticmethod
    def _header(buf: bytes) -> tuple[int, bool, int, int, bytes] | None:
        """(header size, fin, opcode, payload length, mask) once ``buf`` holds the header."""
        if len(buf) < 2:
            return None
        fin, opcode = bool(buf[0] & 0x80), buf[0] & 0x0F
        masked, n = bool(buf[1] & 0x80), buf[1] & 0x7F
        size = 2
        if n == 126:
            size += 2
        elif n == 127:
            size += 8
        if masked:
            size += 4
        if len(buf) < size:
            return None
        if n == 126:
            n = int.from_bytes(buf[2:4], "big")
        elif n == 127:
            n = int.from_bytes(buf[2:10], "big")
        mask = buf[size - 4:size] if masked else b""
        return size, fin, opcode, n, mask

    def feed(self, chunk: bytes) -> list[Piece]:
        """The pieces of data frames in one received chunk, in order."""
        out: list[Piece] = []
        pos = 0
        while pos < len(chunk):
            if self._frame is None:
                take = chunk[pos:pos + 14 - len(self._head)]
                buf = self._head + take
                head = self._header(buf)
                if head is None:
                    self._head = buf
                    pos += len(take)
                    continue
                size, fin, opcode, n, mask = head
                pos += size - len(self._head)
                self._head = b""
                self._frame = (fin, opcode, n, mask)
                self._left, self._index = n, 0
                if n > 0:
                    continue
            fin, opcode, n, mask = self._frame
            part = chunk[pos:pos + self._left]
            pos += len(part)
            if mask:
                part = bytes(b ^ mask[(self._index + i) % 4] for i, b in enumerate(part))
            if opcode not in CONTROL_OPCODES and (part or n == 0):
                out.append(Piece(fin, opcode, self._index, n, part))
            self._index += len(part)
            self._left -= len(part)
            if self._left == 0:
                self._frame = None
        return out


def host_event(p: Piece) -> Any:
    """What the live server posts for a piece (``str``/``bytes`` when whole, else a dict)."""
    if p.whole:
        return p.data.decode("utf-8", "surrogateescape") if p.opcode == 1 else p.data
    return {"final": p.final, "opcode": p.opcode, "index": p.index, "len": p.length,
            "body": p.data}
