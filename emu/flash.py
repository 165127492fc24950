"""SPI flash writes stall both cores (firmware-locking.md H22c), as ESP-IDF's flash driver does.

While the SPI flash is erased or programmed the instruction/data cache is disabled, so neither
core can run code from flash. ESP-IDF makes the other core spin in its IPC task (priority 24,
interrupts off) and then runs the operation on the calling core with interrupts off; only IRAM
code runs. Modelled with the kernel's ordinary objects: ``esp_ipc_call`` into the other core's
``ipc0``/``ipc1`` task (emu/esp_system_tasks.py), a semaphore hand-off that waits until it has
stopped, and both cores inside a critical section busy-waiting until the operation ends. So
every task on both cores is held off for the operation's time, ticks and interrupts included,
and a trace shows ``ipcN`` and the writer running with interrupts off on both cores.

Times (``FLASH_TIMES``) are the typical figures of 3.3 V SPI NOR flash datasheets (a 4 KiB
sector erase ~45 ms typical, up to 300-400 ms; a 256-byte page program ~0.7 ms typical, up to
3 ms): an estimate, not a measurement of the XIAO's chip. Each sector erase and each page
program is its own stall (ESP-IDF re-enables the cache between operations). A LittleFS file
write is modelled as one sector erase, the data's pages and one metadata page
(:func:`littlefs_file_write`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

FLASH_TIMES: dict[str, int] = {
    "sector_erase_us": 45_000,  # 4 KiB sector erase, typical
    "page_program_us": 700,  # 256-byte page program, typical
}
SECTOR_BYTES = 4096
PAGE_BYTES = 256


@dataclass
class FlashStats:
    """What the flash did in this boot (tests and summaries)."""

    erases: int = 0
    programs: int = 0
    stalls: list[tuple[int, int, str]] = field(default_factory=list)  # (start, end, op)


class _FlashOp:
    """The per-boot objects of the stall: the hand-off semaphore, the muxes, the stats."""

    def __init__(self, k: Any) -> None:
        from emu.freertos import portMUX_TYPE, vQueueAddToRegistry, xSemaphoreCreateBinary
        self.k = k
        self.ack = xSemaphoreCreateBinary()
        vQueueAddToRegistry(self.ack, "spi_flash_op_can_start")
        self.mux = [portMUX_TYPE(f"ipc{i} (flash op)") for i in range(2)]
        self.writer_mux = portMUX_TYPE("spi_flash_op (writer)")
        self.duration_ns = 0
        self.end_ns = 0
        self.stats = FlashStats()

    def _block_func(self, core: int) -> None:
        """spi_flash_op_block_func, in ipc<core>: stop this core until the operation ends."""
        from emu.freertos import portENTER_CRITICAL, portEXIT_CRITICAL, xSemaphoreGive
        k = self.k
        portENTER_CRITICAL(self.mux[core])
        self.end_ns = k.now_ns + self.duration_ns  # the operation starts now
        xSemaphoreGive(self.ack)
        k.cpu_ns(self.end_ns - k.now_ns, deadline=True)
        portEXIT_CRITICAL(self.mux[core])

    def stall(self, op: str, us: int) -> None:
        """Stall both cores for ``us`` from the running task (the writer)."""
        from emu.esp_system_tasks import esp_ipc_call
        from emu.freertos import (
            portENTER_CRITICAL,
            portEXIT_CRITICAL,
            portMAX_DELAY,
            xSemaphoreTake,
        )
        k = self.k
        core = k._cur.core
        self.duration_ns = int(us) * 1000
        esp_ipc_call(1 - core, self._block_func, 1 - core)
        xSemaphoreTake(self.ack, portMAX_DELAY)  # the other core now spins, interrupts off
        portENTER_CRITICAL(self.writer_mux)
        t0 = k.now_ns
        k.cpu_ns(self.end_ns - k.now_ns, deadline=True)
        portEXIT_CRITICAL(self.writer_mux)
        self.stats.stalls.append((t0, k.now_ns, op))


def _op(k: Any) -> _FlashOp:
    op = k.locals.get("flash_op")
    if op is None:
        op = k.locals["flash_op"] = _FlashOp(k)
    return op


def flash_stall(op: str, us: int) -> bool:
    """One flash operation of ``us`` stalling both cores; False (nothing) outside a task."""
    from emu.kernel import running_kernel
    k = running_kernel()
    if k is None or k._cur is None or k._isr_core is not None or us <= 0:
        return False
    if k.cores[k._cur.core].crit:
        raise RuntimeError("flash operation inside a critical section")
    _op(k).stall(op, us)
    return True


def flash_erase_sector() -> bool:
    """Erase one 4 KiB sector."""
    from emu.kernel import running_kernel
    ok = flash_stall("erase", FLASH_TIMES["sector_erase_us"])
    if ok:
        _op(running_kernel()).stats.erases += 1
    return ok


def flash_program(nbytes: int) -> int:
    """Program ``nbytes`` page by page; returns the number of page operations."""
    from emu.kernel import running_kernel
    pages = max(1, -(-int(nbytes) // PAGE_BYTES))
    for _ in range(pages):
        if not flash_stall("program", FLASH_TIMES["page_program_us"]):
            return 0
        _op(running_kernel()).stats.programs += 1
    return pages


def littlefs_file_write(nbytes: int) -> None:
    """A LittleFS file of ``nbytes`` committed: one sector erase per 4 KiB, pages, metadata."""
    for _ in range(max(1, -(-int(nbytes) // SECTOR_BYTES))):
        if not flash_erase_sector():
            return
    flash_program(nbytes)
    flash_program(1)  # the metadata commit


def flash_stats() -> FlashStats | None:
    """This boot's flash statistics (None before the first flash operation)."""
    from emu.kernel import running_kernel
    k = running_kernel()
    op = None if k is None else k.locals.get("flash_op")
    return None if op is None else op.stats


__all__ = ["FLASH_TIMES", "FlashStats", "flash_erase_sector", "flash_program", "flash_stall",
           "flash_stats", "littlefs_file_write"]
