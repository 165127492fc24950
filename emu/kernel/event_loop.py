"""The event loop and virtual time: integer-nanosecond time, the event heap, kernel-context
callbacks (:class:`Handle`), boot, and the loop that alternates running a core's task with
popping the next event.

Python code runs in zero virtual time; time passes only when the loop pops an event (or a
fast path in the cost and blocking modules jumps to a time nothing can precede). The loop is
the innermost code of every run, so it keeps its state in locals and calls the scheduler's
methods directly.
"""

from __future__ import annotations

import heapq
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from emu.kernel.config import NS_PER_TICK

if TYPE_CHECKING:
    from emu.kernel import Kernel

_heappush = heapq.heappush


class Handle:
    """A scheduled kernel-context callback; ``cancel()`` stops it from running."""

    __slots__ = ("ev", "kernel", "waker")

    def __init__(self, ev: list, kernel: Kernel, waker: bool) -> None:
        self.ev = ev
        self.kernel = kernel
        self.waker = waker

    def cancel(self) -> None:
        if self.ev[2] is not None:
            self.ev[2] = None
            if self.waker:
                self.kernel._n_wakers -= 1

    @property
    def pending(self) -> bool:
        return self.ev[2] is not None


class EventLoop:
    """Kernel mixin: virtual time, the event heap, boot and the event loop."""

    __slots__ = ()

    @property
    def tick_count(self) -> int:
        """Core 0's tick count (1 kHz, from 0 at each boot, 32 bits as TickType_t)."""
        return ((self.now_ns - self.boot_ns) // NS_PER_TICK) & 0xFFFFFFFF

    def tick_now(self) -> int:
        """Ticks since this boot, unwrapped (for timeout arithmetic)."""
        return (self.now_ns - self.boot_ns) // NS_PER_TICK

    @property
    def uptime_ns(self) -> int:
        """Virtual time since this boot (what millis(), micros() and esp_timer count)."""
        return self.now_ns - self.boot_ns

    def call_at(self, t_ns: int, fn: Callable, *args: Any, waker: bool = False) -> Handle:
        """Run ``fn(*args)`` in kernel context at ``t_ns``. ``waker``: it may wake tasks."""
        if t_ns < self.now_ns:
            t_ns = self.now_ns
        self._seq += 1
        ev = [int(t_ns), self._seq, fn, args, False]
        heapq.heappush(self._heap, ev)
        if waker:
            self._n_wakers += 1
            ev[2] = self._waker_call
            ev[3] = (fn, args)
        return Handle(ev, self, waker)

    def _waker_call(self, fn: Callable, args: tuple) -> None:
        self._n_wakers -= 1
        fn(*args)

    def _at(self, t_ns: int, fn: Callable, *args: Any) -> list:
        seq = self._seq = self._seq + 1
        ev = [t_ns, seq, fn, args, True]
        _heappush(self._heap, ev)
        return ev

    @property
    def has_pending_events(self) -> bool:
        """Whether any scheduled event is still to run."""
        return any(ev[2] is not None for ev in self._heap)

    def _boot(self, at_ns: int) -> None:
        if self._strategy is not None:
            self._strategy.begin(self)  # before the first choice: core 1's tick phase
        self.tick_phase_ns = self.choose("tick_phase", 1000) * 1000
        self._at(at_ns, self._start_main)
        for hook in self._h.on_start:
            hook(self)

    def _start_main(self) -> None:
        self._main_started = True
        t = self.create_task(self._app_main_wrapper, "main", 3584, None, 1, 0, site="esp-idf")
        t.extra["main"] = True
        from emu.timers import TimerService  # vTaskStartScheduler: xTimerCreateTimerTask
        TimerService.get(self)

    def _app_main_wrapper(self, _arg: Any) -> None:
        self._app_main()

    def _loop(self, until_ns: int | None) -> bool:
        """The event loop; returns True when the run is over (not merely paused at until)."""
        heap = self._heap
        c0, c1 = self.cores
        pop = heapq.heappop
        while not self._stop:
            if c0.runnable or c1.runnable:
                t = self._pick_runnable()
                if t is None:
                    return True
                self._cur = self.actor = t
                t.glet.switch(t)
                self._cur = self.actor = None
                if self._restart_pending:
                    self._restart_pending = False
                    self._do_restart()
                    c0, c1 = self.cores
                continue
            if self._main_started:
                if self._n_alive <= 0:
                    return True  # no task left
                if self._n_active <= 0 and self._n_wakers <= 0:
                    self._report_deadlock()
                    return True
            if not heap:
                return True
            ev = heap[0]
            if until_ns is not None and ev[0] > until_ns:
                self.now_ns = max(self.now_ns, until_ns)
                return False
            pop(heap)
            fn = ev[2]
            if fn is None:
                continue
            self.now_ns = ev[0]
            fn(*ev[3])
            if self._restart_pending:
                self._restart_pending = False
                self._do_restart()
                c0, c1 = self.cores
        return True
