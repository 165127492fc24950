"""I2C fault descriptions and their triggers (at a time, on the n-th transaction, seeded chance).

A `Fault` is attached to a bus with `bus.add_fault(f)`. On every transaction the bus asks each
fault whether it fires (`Fault.check`). Matching filters: target address, direction
("w": a write or the write part of a write-read; "r": a read or the read part) and a time window.
Triggers, combinable with the window:

* `nth`: fires on the nth matching transaction (1-based) and the `count - 1` following ones;
* `probability`: each matching transaction fires with that chance, drawn from the bus's seeded
  stream (`k.rng("i2c.<bus>.faults")`), at most `count` times (None = unlimited);
* neither: every matching transaction inside the window fires, at most `count` times.

Kinds (`FaultKind`): address NACK, data NACK at `byte_index`, timeout (the device stretches SCL
for `stretch_ns`, None = for ever, so the controller gives up at the Wire timeout), SDA held low
until `clocks` SCL clocks are bit-banged on the pins (or, with `duration_ns`, until that time
is over), corrupted read bytes (`xor_mask` on
`byte_index`, random when None), and device power loss for `duration_ns` (NACK while off,
power-on state after).
"""

from __future__ import annotations

import random
from dataclasses import dataclass, field

ADDR_NACK = "addr_nack"
DATA_NACK = "data_nack"
TIMEOUT = "timeout"
SDA_STUCK = "sda_stuck"
CORRUPT = "corrupt"
POWER_LOSS = "power_loss"
FaultKind = str
KINDS = (ADDR_NACK, DATA_NACK, TIMEOUT, SDA_STUCK, CORRUPT, POWER_LOSS)


@dataclass
class Fault:
    """One injectable bus fault with its filters and trigger (see module docstring)."""

    kind: FaultKind
    addr: int | None = None
    rw: str | None = None
    at_ns: int | None = None
    until_ns: int | None = None
    nth: int | None = None
    probability: float | None = None
    count: int | None = 1
    byte_index: int | None = 0
    xor_mask: int | None = None
    stretch_ns: int | None = None
    clocks: int = 9
    duration_ns: int | None = None
    seen: int = field(default=0, compare=False)
    fired: int = field(default=0, compare=False)
    fired_at_ns: list[int] = field(default_factory=list, compare=False, repr=False)

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"unknown fault kind {self.kind!r}")
        if self.rw not in (None, "w", "r"):
            raise ValueError("rw must be None, 'w' or 'r'")

    @property
    def exhausted(self) -> bool:
        """True when the fault can no longer fire."""
        return self.count is not None and self.fired >= self.count

    @property
    def time_only(self) -> bool:
        """True for a fault triggered only by time (no nth, no probability)."""
        return self.nth is None and self.probability is None

    def in_window(self, t_ns: int) -> bool:
        """True if t_ns lies in the fault's time window."""
        return (self.at_ns is None or t_ns >= self.at_ns) and (
            self.until_ns is None or t_ns < self.until_ns
        )

    def check(self, addr: int, rw: str, t_ns: int, rng: random.Random | None) -> bool:
        """Count a matching transaction and tell whether the fault fires on it."""
        if self.addr is not None and addr != self.addr:
            return False
        if self.rw is not None and rw != self.rw:
            return False
        if not self.in_window(t_ns) or self.exhausted:
            return False
        self.seen += 1
        if self.nth is not None:
            fire = self.seen >= self.nth
        elif self.probability is not None:
            fire = (rng or random.Random(0)).random() < self.probability
        else:
            fire = True
        if fire:
            self.fired += 1
            self.fired_at_ns.append(t_ns)
        return fire


def addr_nack(addr: int | None = None, **kw: object) -> Fault:
    """Address NACK fault."""
    return Fault(ADDR_NACK, addr=addr, **kw)  # type: ignore[arg-type]


def data_nack(addr: int | None = None, byte_index: int = 0, **kw: object) -> Fault:
    """Data NACK on write data byte `byte_index` (0 = the first byte after the address)."""
    return Fault(DATA_NACK, addr=addr, byte_index=byte_index, **kw)  # type: ignore[arg-type]


def timeout(addr: int | None = None, stretch_ns: int | None = None, **kw: object) -> Fault:
    """Clock stretching by the device for stretch_ns (None = until the controller gives up)."""
    return Fault(TIMEOUT, addr=addr, stretch_ns=stretch_ns, **kw)  # type: ignore[arg-type]


def sda_stuck(addr: int | None = None, clocks: int = 9, **kw: object) -> Fault:
    """SDA held low by a device until `clocks` SCL clocks are bit-banged."""
    return Fault(SDA_STUCK, addr=addr, clocks=clocks, **kw)  # type: ignore[arg-type]


def corrupt(addr: int | None = None, byte_index: int | None = None, xor_mask: int | None = None,
            **kw: object) -> Fault:
    """Corrupted read byte (random byte/mask when None)."""
    return Fault(CORRUPT, addr=addr, rw="r", byte_index=byte_index, xor_mask=xor_mask,
                 **kw)  # type: ignore[arg-type]


def power_loss(addr: int, duration_ns: int | None = None, **kw: object) -> Fault:
    """Device power loss for duration_ns (None = until restored by hand)."""
    return Fault(POWER_LOSS, addr=addr, duration_ns=duration_ns, **kw)  # type: ignore[arg-type]
