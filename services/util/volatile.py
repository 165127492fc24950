"""A C ``volatile`` word shared between tasks, as the chip executes it: a relaxed atomic.

firmware-locking.md lists the firmware's volatile flags and counters as "volatile flags (no
ordering guarantees)". On the ESP32-S3 an aligned load or store of a word is one instruction,
so it cannot tear; what ``volatile`` does not give is ordering. That is exactly a relaxed
``std::atomic``: the word itself is never reported as a data race, and plain data handed from
one task to another through it still is (relaxed orders nothing). Use it only for fields the
firmware declares ``volatile`` and that are one word wide.
"""

from __future__ import annotations

from typing import Any

from emu.atomic import Atomic, memory_order_relaxed, memory_order_seq_cst


class volatile_field(property):  # noqa: N801 - reads like a declaration, as shared_field
    """A class-level declaration: ``obj.attr`` is a relaxed load, ``obj.attr = v`` a relaxed
    store of the instance's :class:`emu.atomic.Atomic` (named ``ClassName.attr``)."""

    order = memory_order_relaxed

    def __init__(self, default: Any = 0, *, name: str | None = None,
                 bits: int | None = None) -> None:
        super().__init__()
        self.default = default
        self.name = name
        self.bits = bits
        self.attr = ""

    def __set_name__(self, owner: type, name: str) -> None:
        self.attr = "_volatile_" + name
        if self.name is None:
            self.name = f"{owner.__name__}.{name}"
        cell = self.cell
        order = self.order

        def load(obj: Any) -> Any:
            return cell(obj).load(order)

        def store(obj: Any, value: Any) -> None:
            cell(obj).store(value, order)

        super().__init__(load, store, None, self.__doc__)

    def cell(self, obj: Any) -> Atomic:
        """The instance's word (created with the default on first use)."""
        c = getattr(obj, self.attr, None)
        if c is None:
            c = Atomic(str(self.name), self.default, bits=self.bits, site=str(self.name))
            setattr(obj, self.attr, c)
        return c


class atomic_field(volatile_field):  # noqa: N801
    """A ``std::atomic`` word with the default (sequentially consistent) loads and stores, as
    fix options use to order a flag hand-off: a store releases, a load acquires."""

    order = memory_order_seq_cst
