"""The cost of Serial on the XIAO ESP32-S3: the USB-CDC (HWCDC) TX ring buffer and its drain.

On this board ``Serial`` is arduino-esp32's HWCDC (the USB Serial/JTAG controller). A write
goes into a 256-byte ring buffer that the controller's interrupt hands to the host 64 bytes at
a time as the host reads. Modelled here, as a documented cost (``k.hw["hwcdc"]``, set by the
assembly from the scenario's ``[serial]`` table; without it Serial costs nothing):

- No host attached (``host_attached = false``): HWCDC's "not connected" path keeps the newest
  bytes in the ring and drops the oldest; a print never waits.
- Host attached: the ring drains at ``drain_bytes_per_s`` (an estimate). A write puts what fits
  at once; for the rest the writer polls as HWCDC::write does: it stores what has drained, and
  when nothing more fits it sleeps one tick (``delay(1)``) and tries again, giving up (the rest
  is lost, the port counts as disconnected until the host reads again) after ``TX_TIMEOUT_MS``
  polls without progress. Writers are serialised by HWCDC's ``tx_lock`` (a mutex taken with
  the same 100 ms timeout; a write that cannot get it is lost). The wait shows in a trace as
  the task's 1 ms delays inside a "HWCDC TX full" marker range.

Not modelled: the 64-byte packet granularity (the drain is continuous), CPU time of the copy,
and the wait's effect on the Serial log's timestamps (a line is logged when it is printed).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

TX_BUFFER_BYTES = 256  # HWCDC::begin: setTxBufferSize(256) unless preset
TX_TIMEOUT_MS = 100  # HWCDC's tx_timeout_ms default (tx_lock wait; polls without progress)
NS_PER_S = 1_000_000_000


@dataclass
class HWCDCStats:
    """What the port did (test and summary side)."""

    bytes_written: int = 0
    bytes_dropped: int = 0
    waits: int = 0
    wait_ns: int = 0
    lock_timeouts: int = 0
    longest_wait_ns: int = 0
    wait_spans: list[tuple[int, int, str]] = field(default_factory=list)  # (start, end, task)


class HWCDC:
    """The TX side of the USB-CDC port: ring fill level, drain, the writers' waits."""

    def __init__(self, host_attached: bool = False, drain_bytes_per_s: float = 256_000.0,
                 tx_buffer_bytes: int = TX_BUFFER_BYTES) -> None:
        if drain_bytes_per_s <= 0:
            raise ValueError(f"drain_bytes_per_s must be > 0, not {drain_bytes_per_s!r}")
        if tx_buffer_bytes < 1:
            raise ValueError(f"tx_buffer_bytes must be >= 1, not {tx_buffer_bytes!r}")
        self.host_attached = bool(host_attached)
        self.rate = int(round(drain_bytes_per_s))
        self.size = int(tx_buffer_bytes)
        self.connected = self.host_attached
        self.level = 0
        self._t_ns = 0
        self._rem = 0  # drain remainder in byte*ns (exact integer drain)
        self._lock: Any = None
        self._lock_boot = -1
        self.stats = HWCDCStats()

    # ---- the ring -------------------------------------------------------------------------
    def _drain(self, now_ns: int) -> None:
        if not self.host_attached or now_ns <= self._t_ns:
            self._t_ns = max(self._t_ns, now_ns)
            return
        acc = (now_ns - self._t_ns) * self.rate + self._rem
        gone, self._rem = divmod(acc, NS_PER_S)
        if gone:
            self.connected = True  # the host picked data up (the IN_EMPTY interrupt)
        self.level = max(0, self.level - gone)
        if self.level == 0:
            self._rem = 0
        self._t_ns = now_ns

    def free(self, now_ns: int) -> int:
        """Free bytes in the ring at ``now_ns``."""
        self._drain(now_ns)
        return self.size - self.level

    # ---- a write --------------------------------------------------------------------------
    def write(self, k: Any, nbytes: int) -> int:
        """Serial.write of ``nbytes`` from the running task; returns the bytes accepted."""
        if nbytes <= 0:
            return 0
        st = self.stats
        self._drain(k.now_ns)
        if not self.connected or k._cur is None or k._isr_core is not None \
                or k.cores[k._cur.core].crit or k.cores[k._cur.core].sched_suspended:
            keep = min(nbytes, self.size)  # FIFO policy: the newest bytes stay
            st.bytes_dropped += max(0, self.level + keep - self.size) + (nbytes - keep)
            self.level = min(self.size, self.level + keep)
            st.bytes_written += nbytes
            return nbytes
        return self._blocking_write(k, nbytes)

    def _tx_lock(self, k: Any) -> Any:
        from emu.freertos import vQueueAddToRegistry, xSemaphoreCreateMutex
        if self._lock is None or self._lock_boot != k.boot_count:
            self._lock = xSemaphoreCreateMutex()
            vQueueAddToRegistry(self._lock, "HWCDC tx_lock")
            self._lock_boot = k.boot_count
        return self._lock

    def _blocking_write(self, k: Any, nbytes: int) -> int:
        from emu.freertos import pdMS_TO_TICKS, pdTRUE, vTaskDelay, xSemaphoreGive, xSemaphoreTake
        from emu.trace import markers
        st = self.stats
        lock = self._tx_lock(k)
        if xSemaphoreTake(lock, pdMS_TO_TICKS(TX_TIMEOUT_MS)) != pdTRUE:
            st.lock_timeouts += 1
            st.bytes_dropped += nbytes
            return 0
        left = nbytes
        put = min(left, self.free(k.now_ns))
        self.level += put
        left -= put
        if left:
            t0 = k.now_ns
            st.waits += 1
            markers.begin("HWCDC TX full")
            tries = TX_TIMEOUT_MS
            while left and self.connected:
                put = min(left, self.free(k.now_ns))
                self.level += put
                left -= put
                if not left:
                    break
                if put:
                    tries = TX_TIMEOUT_MS
                    continue
                tries -= 1
                if tries == 0:
                    self.connected = False  # "write failed due to waiting USB Host - timeout"
                    break
                vTaskDelay(1)
            markers.end("HWCDC TX full")
            dur = k.now_ns - t0
            st.wait_ns += dur
            st.longest_wait_ns = max(st.longest_wait_ns, dur)
            st.wait_spans.append((t0, k.now_ns, k._cur.name))
        xSemaphoreGive(lock)
        st.bytes_written += nbytes - left
        st.bytes_dropped += left
        return nbytes - left


def hwcdc_write(k: Any, nbytes: int) -> None:
    """The Serial write hook: charge ``nbytes`` to the port model if the machine has one."""
    cdc = k.hw.get("hwcdc")
    if cdc is not None:
        cdc.write(k, nbytes)


__all__ = ["HWCDC", "HWCDCStats", "TX_BUFFER_BYTES", "TX_TIMEOUT_MS", "hwcdc_write"]
