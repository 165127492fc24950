"""Ordered chunk output with compression on a worker thread, off the kernel's thread.

``zlib`` releases the GIL while it deflates, so the recorder hands each raw chunk to a worker
that compresses and writes it while the run goes on. Chunks are written strictly in the order
they were put, so the bytes are the same as writing inline (``threaded=False``).
"""

from __future__ import annotations

import queue
import threading
import zlib
from typing import IO

from emu.trace.format import chunk_bytes

_STOP = None


class ChunkSink:
    """Writes ``(tag, n, raw, level)`` chunks to ``out`` in order; :meth:`close` drains it."""

    def __init__(self, out: IO[bytes], threaded: bool = True, depth: int = 4) -> None:
        self.out = out
        self.error: BaseException | None = None
        self._q: queue.Queue | None = None
        self._thread: threading.Thread | None = None
        if threaded:
            self._q = queue.Queue(maxsize=depth)  # bounded: at most `depth` raw chunks held
            self._thread = threading.Thread(target=self._work, name="bbtrace-writer",
                                            daemon=True)
            self._thread.start()

    def _write(self, tag: bytes, n: int, raw: bytes, level: int) -> None:
        self.out.write(chunk_bytes(tag, n, zlib.compress(raw, level) if level else raw))

    def _work(self) -> None:
        q = self._q
        assert q is not None
        while True:
            item = q.get()
            if item is _STOP:
                return
            if self.error is None:
                try:
                    self._write(*item)
                except BaseException as e:  # noqa: BLE001 - reported by close()
                    self.error = e

    def put(self, tag: bytes, n: int, raw: bytes, level: int) -> None:
        """Compress ``raw`` at ``level`` (0: store) and write it as one chunk."""
        if self._q is None:
            self._write(tag, n, raw, level)
        else:
            self._q.put((tag, n, raw, level))

    def close(self) -> None:
        """Wait until every chunk is written (re-raises a write error)."""
        if self._q is not None and self._thread is not None:
            self._q.put(_STOP)
            self._thread.join()
            self._q = None
        if self.error is not None:
            raise self.error
