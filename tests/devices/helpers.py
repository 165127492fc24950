"""Fakes and helpers for the device tests: a clock-only kernel, small worlds, a run helper."""

from __future__ import annotations

import math
import random
from collections.abc import Callable
from typing import Any

from devices.i2c_bus import I2CBus


class FakeKernel:
    """The kernel surface devices and the bus use, without tasks (time set by hand)."""

    def __init__(self, seed: int = 0) -> None:
        self.now_ns = 0
        self.events: list[tuple[str, dict[str, Any]]] = []
        self.findings: list[tuple[str, str, dict[str, Any]]] = []
        self.monitors = (object(),)
        self.seed = seed
        self._rngs: dict[str, random.Random] = {}
        self.timers: list[tuple[int, Callable[..., None], tuple[Any, ...]]] = []

    def event(self, kind: str, **fields: Any) -> None:
        self.events.append((kind, fields))

    def i2c_event(self, bus: str, addr: int, rw: str, nbytes: int, start_ns: int, dur_ns: int,
                  result: str) -> None:
        self.event("i2c", bus=bus, addr=addr, rw=rw, nbytes=nbytes, start_ns=start_ns,
                   dur_ns=dur_ns, result=result)

    def report(self, kind: str, message: str, **fields: Any) -> None:
        self.findings.append((kind, message, fields))

    def rng(self, name: str) -> random.Random:
        return self._rngs.setdefault(name, random.Random(f"{self.seed}:{name}"))

    def call_at(self, t_ns: int, fn: Callable[..., None], *args: Any) -> None:
        self.timers.append((t_ns, fn, args))

    def advance(self, t_ns: int) -> None:
        """Move time to t_ns, running due timers in order."""
        while True:
            due = sorted((t for t in self.timers if t[0] <= t_ns), key=lambda t: t[0])
            if not due:
                break
            t, fn, args = due[0]
            self.timers.remove(due[0])
            self.now_ns = max(self.now_ns, t)
            fn(*args)
        self.now_ns = max(self.now_ns, t_ns)


class ImuWorld:
    """A world that turns at a constant yaw rate (deg/s, CCW positive)."""

    def __init__(self, rate_dps: float = 0.0) -> None:
        self.rate_dps = rate_dps
        self.t = 0

    def advance_to(self, t_ns: int) -> None:
        self.t = max(self.t, t_ns)

    def imu_truth(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        return (0.0, 0.0, math.radians(self.rate_dps)), (0.0, 0.0, 9.80665)


class TofWorld:
    """A world with fixed per-zone ranges."""

    def __init__(self, dist: list[float], valid: list[bool] | None = None) -> None:
        self.dist = dist
        self.valid = valid if valid is not None else [True] * 64

    def advance_to(self, t_ns: int) -> None:
        pass

    def tof_truth(self) -> tuple[list[float], list[bool]]:
        return self.dist, self.valid


class MotorWorld:
    """Records set_motor_duties calls."""

    def __init__(self) -> None:
        self.duties: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
        self.calls: list[tuple[float, ...]] = []

    def advance_to(self, t_ns: int) -> None:
        pass

    def set_motor_duties(self, d: tuple[float, ...]) -> None:
        self.duties = tuple(d)
        self.calls.append(self.duties)


def make_bus(*devices: Any, freq: int = 400_000, record: bool = True) -> I2CBus:
    """A bus with the given devices attached."""
    bus = I2CBus(freq_hz=freq)
    bus.record = record
    for d in devices:
        bus.attach_device(d)
    return bus


def run(bus: I2CBus, app: Callable[[], Any], until_ms: float, **kw: Any) -> Any:
    """Run `app` as app_main on a fresh kernel with bus as i2c0 (Wire begun at 400 kHz)."""
    from emu import Kernel
    from emu.arduino import Wire

    k = Kernel(seed=kw.pop("seed", 0), **kw)
    k.hw["i2c0"] = bus
    bus.attach(k)

    def app_main() -> None:
        Wire.begin(5, 6)
        Wire.setClock(400_000)
        Wire.setTimeOut(100)
        app()

    k.run(app_main, until_ms=until_ms)
    return k


def segments(bus: I2CBus, addr: int | None = None) -> list[tuple[str, bytes, int]]:
    """(rw, data, result) of the recorded segments, optionally for one address."""
    return [(r.rw, r.data, r.result) for r in bus.log if addr is None or r.addr == addr]
