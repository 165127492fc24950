"""Register maps declared as data (Renode style): name, address, reset value, access, write mask."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class Reg:
    """One 8-bit register: `access` is "R", "W" or "RW"; `mask` selects the writable bits."""

    addr: int
    name: str
    reset: int = 0x00
    access: str = "RW"
    mask: int = 0xFF


class RegisterFile:
    """A 256-byte register space built from `Reg` declarations: values, reset image, write masks."""

    __slots__ = ("regs", "by_name", "reset_image", "wmask", "values")

    def __init__(self, regs: tuple[Reg, ...], size: int = 256) -> None:
        self.regs = regs
        self.by_name = {r.name: r.addr for r in regs}
        image = bytearray(size)
        wmask = bytearray(b"\xff" * size)  # undeclared registers: plain RW stubs
        for r in regs:
            image[r.addr] = r.reset
            wmask[r.addr] = r.mask if "W" in r.access else 0x00
        self.reset_image = bytes(image)
        self.wmask = bytes(wmask)
        self.values = bytearray(image)

    def reset(self) -> None:
        """Restore every register to its reset value."""
        self.values[:] = self.reset_image

    def store(self, addr: int, value: int) -> int:
        """Write `value` through the register's write mask; returns the new value."""
        m = self.wmask[addr]
        v = (self.values[addr] & ~m & 0xFF) | (value & m)
        self.values[addr] = v
        return v

    def __getitem__(self, addr: int) -> int:
        return self.values[addr]

    def addr(self, name: str) -> int:
        """Address of the register called `name`."""
        return self.by_name[name]
