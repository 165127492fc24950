"""Pacing: virtual time follows the wall clock at a speed factor, and says when it falls behind.

The wall clock only decides *when* the host side posts inputs and how far it runs the robot;
every input is stamped with its virtual arrival time (and recorded), so the emulation stays
deterministic. When the robot cannot keep up, virtual time is not slowed down in silence: the
lag (wall-mapped target minus virtual now) is shown, and once it passes MAX_LAG_NS the clock is
re-anchored (inputs would otherwise wait ever longer for the robot to reach their arrival time)
and the re-anchoring is reported with the virtual time given up, so the slowdown is never silent.
"""

from __future__ import annotations

import time
from collections.abc import Callable

QUANTUM_NS = 1000  # targets and arrival times are whole microseconds
MAX_SLICE_NS = 20_000_000  # the robot runs at most 20 ms of virtual time per slice
LAG_REPORT_NS = 100_000_000  # lag above this is reported
LAG_REPORT_EVERY_S = 5.0
MAX_LAG_NS = 250_000_000  # behind by more than this: re-anchor the wall clock, and say so


class Pacer:
    """Maps the wall clock to virtual time: ``v0 + speed * (wall - wall0)``."""

    def __init__(self, speed: float = 1.0, clock: Callable[[], float] = time.monotonic) -> None:
        if not speed > 0 or speed != speed or speed == float("inf"):
            raise ValueError(f"--speed must be a positive finite number, not {speed}")
        self.speed = speed
        self.clock = clock
        self.wall0 = clock()
        self.v0 = 0
        self.max_lag_ns = 0
        self.given_up_ns = 0  # wall-mapped virtual time skipped by re-anchoring, in all
        self.reanchors = 0
        self._last_report = -LAG_REPORT_EVERY_S

    def start(self, now_ns: int) -> None:
        """Virtual ``now_ns`` is now."""
        self.wall0 = self.clock()
        self.v0 = now_ns

    def target_ns(self) -> int:
        """The virtual time the wall clock asks for now (whole microseconds)."""
        t = self.v0 + int((self.clock() - self.wall0) * self.speed * 1e9)
        return t - t % QUANTUM_NS

    def arrival_ns(self, now_ns: int) -> int:
        """The virtual arrival time of an input arriving now (never before ``now_ns``)."""
        return max(now_ns, self.target_ns())

    def next_slice_ns(self, now_ns: int) -> int:
        """How far to run the robot next: the target, at most MAX_SLICE_NS ahead."""
        return min(self.target_ns(), now_ns + MAX_SLICE_NS)

    def lag_ns(self, now_ns: int) -> int:
        """How far virtual time is behind the wall clock (0 when it keeps up)."""
        lag = max(0, self.target_ns() - now_ns)
        self.max_lag_ns = max(self.max_lag_ns, lag)
        return lag

    def lag_report(self, now_ns: int) -> str | None:
        """Re-anchor when too far behind; a line saying so, at most every LAG_REPORT_EVERY_S."""
        lag = self.lag_ns(now_ns)
        if lag > MAX_LAG_NS:
            self.given_up_ns += lag
            self.reanchors += 1
            self.start(now_ns)
        w = self.clock()
        if lag < LAG_REPORT_NS or w - self._last_report < LAG_REPORT_EVERY_S:
            return None
        self._last_report = w
        return (f"bugbot-emu serve: the emulator cannot keep up with the wall clock at speed "
                f"{self.speed:g}: {lag / 1e6:.0f} ms behind now, "
                f"{self.given_up_ns / 1e6:.0f} ms of wall-clock time given up in all (the robot "
                f"runs slower than real time); try a lower --speed")
