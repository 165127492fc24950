"""esp_restart: every task ends (their ``finally`` blocks run, deterministically), the boot
banner is printed, the machine is reset and the app starts again; devices and events not
tied to a task keep their state."""

from __future__ import annotations

import heapq

from greenlet import greenlet

from emu.errors import TaskKilled
from emu.kernel.tcb import DELETED


class _Restart(BaseException):
    """Unwinds the task that called esp_restart."""


class Restart:
    """Kernel mixin: esp_restart, and ending every task."""

    __slots__ = ()

    def restart(self) -> None:
        """esp_restart: every task ends and the app starts again; devices keep their state."""
        self._restart_pending = True
        if self._cur is not None and self._isr_core is None:
            raise _Restart()

    def _do_restart(self) -> None:
        self._kill_all()
        kept = [ev for ev in self._heap if not ev[4] and ev[2] is not None]
        self._heap[:] = kept
        heapq.heapify(self._heap)
        self.boot_count += 1
        self.locals = {}
        self.sys = {}
        self.serial_write_line("ets Jun  8 2016 00:22:57")
        self.serial_write_line("rst:0xc (RTC_SW_CPU_RST),boot:0x8 (SPI_FAST_FLASH_BOOT)")
        self._reset_machine()
        self.boot_ns = self.now_ns  # the new boot's time zero: ticks, millis and esp_timer
        self._boot(self.now_ns + self.boot_time_ns)

    def _kill_all(self) -> None:
        self._dying = True
        for t in list(self.tasks):
            g = t.glet
            if not t.is_idle:
                t.state = DELETED
            if g is not None and not g.dead and g is not greenlet.getcurrent():
                self._cur = self.actor = t
                try:
                    g.throw(TaskKilled())
                except TaskKilled:
                    pass
        self._cur = self.actor = None
        self._dying = False
