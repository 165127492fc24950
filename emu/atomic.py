"""``std::atomic`` on the virtual machine: loads, stores and read-modify-writes with C++ orders.

Each operation is a scheduling point and is indivisible, as on the chip. The machine executes
them sequentially consistently; the memory order decides only the happens-before edges the
race detectors see, following C++'s rules:

- a store or RMW with ``release``, ``acq_rel`` or ``seq_cst`` releases; a load or RMW with
  ``acquire``, ``consume``, ``acq_rel`` or ``seq_cst`` acquires, and synchronizes with the
  release sequence of the value it reads;
- a release sequence is headed by a store and continued only by read-modify-writes (of any
  order), so a later plain store, relaxed or not, starts a new one;
- ``relaxed`` orders nothing, so a relaxed flag hand-off of plain data is still reported as a
  race (the reordering it allows cannot be shown on a sequentially consistent machine).

Atomic accesses are not data accesses: they are never reported as races themselves.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from emu.kernel import caller_site, running_kernel

__all__ = [
    "Atomic", "memory_order_acq_rel", "memory_order_acquire", "memory_order_consume",
    "memory_order_relaxed", "memory_order_release", "memory_order_seq_cst",
]

memory_order_relaxed = "relaxed"
memory_order_consume = "consume"
memory_order_acquire = "acquire"
memory_order_release = "release"
memory_order_acq_rel = "acq_rel"
memory_order_seq_cst = "seq_cst"

_ACQUIRES = frozenset({"consume", "acquire", "acq_rel", "seq_cst"})
_RELEASES = frozenset({"release", "acq_rel", "seq_cst"})
_LOAD_ORDERS = frozenset({"relaxed", "consume", "acquire", "seq_cst"})
_STORE_ORDERS = frozenset({"relaxed", "release", "seq_cst"})
_ALL_ORDERS = _ACQUIRES | _RELEASES | {"relaxed"}


class Atomic:
    """A ``std::atomic<T>`` cell; ``bits`` (e.g. 32) wraps integer results as unsigned C does."""

    __slots__ = ("name", "site", "bits", "_v", "_head")

    def __init__(self, name: str | None = None, value: Any = 0, *, bits: int | None = None,
                 site: str | None = None) -> None:
        self.site = site or caller_site(2)
        self.name = name or f"atomic@{self.site}"
        self.bits = bits
        self._v = self._wrap(value)
        self._head = 0  # the current release sequence (bumped by every plain store)

    def __repr__(self) -> str:
        return f"<Atomic {self.name!r} = {self._v!r}>"

    def _wrap(self, v: Any) -> Any:
        return v & ((1 << self.bits) - 1) if self.bits is not None else v

    def _point(self, order: str, what: str, allowed: frozenset[str]) -> Any:
        """Check the order and pass the scheduling point; the kernel if anyone takes edges."""
        if order not in allowed:
            raise ValueError(f"{what} on {self.name!r}: memory order {order!r} is not one of "
                             f"{sorted(allowed)}")
        k = running_kernel()
        if k is None:  # outside a run (set-up code, checks): a plain access
            return None
        k.sched_point()
        return k if k._mon and k._h.sync else None

    def _edges(self, k: Any, order: str, acquire: bool, release: bool) -> None:
        key = (self, self._head)
        now, actor = k.now_ns, k.actor
        if acquire and order in _ACQUIRES:
            for hook in k._h.sync:
                hook(now, actor, key, False)
        if release and order in _RELEASES:
            for hook in k._h.sync:
                hook(now, actor, key, True)

    # ------------------------------------------------------------------ operations

    def load(self, order: str = memory_order_seq_cst) -> Any:
        """The value; acquires with an acquiring order."""
        k = self._point(order, "load", _LOAD_ORDERS)
        if k is not None:
            self._edges(k, order, True, False)
        return self._v

    def store(self, value: Any, order: str = memory_order_seq_cst) -> None:
        """Replace the value, starting a new release sequence (released with a releasing order)."""
        k = self._point(order, "store", _STORE_ORDERS)
        self._head += 1
        if k is not None:
            self._edges(k, order, False, True)
        self._v = self._wrap(value)

    def _rmw(self, order: str, what: str, fn: Callable[[Any], Any]) -> Any:
        k = self._point(order, what, _ALL_ORDERS)
        if k is not None:  # it reads the sequence it continues, then releases into it
            self._edges(k, order, True, True)
        old = self._v
        self._v = self._wrap(fn(old))
        return old

    def exchange(self, value: Any, order: str = memory_order_seq_cst) -> Any:
        """Store ``value``, return the previous value (a read-modify-write)."""
        return self._rmw(order, "exchange", lambda _old: value)

    def fetch_add(self, v: int, order: str = memory_order_seq_cst) -> Any:
        return self._rmw(order, "fetch_add", lambda old: old + v)

    def fetch_sub(self, v: int, order: str = memory_order_seq_cst) -> Any:
        return self._rmw(order, "fetch_sub", lambda old: old - v)

    def fetch_or(self, v: int, order: str = memory_order_seq_cst) -> Any:
        return self._rmw(order, "fetch_or", lambda old: old | v)

    def fetch_and(self, v: int, order: str = memory_order_seq_cst) -> Any:
        return self._rmw(order, "fetch_and", lambda old: old & v)

    def fetch_xor(self, v: int, order: str = memory_order_seq_cst) -> Any:
        return self._rmw(order, "fetch_xor", lambda old: old ^ v)

    def compare_exchange_strong(self, expected: Any, desired: Any,
                                success: str = memory_order_seq_cst,
                                failure: str | None = None) -> tuple[bool, Any]:
        """If the value equals ``expected`` store ``desired``: (True, expected); else
        (False, the value), a load with the ``failure`` order (as C++ writes it back)."""
        fail = failure if failure is not None else _failure_order(success)
        if fail not in _LOAD_ORDERS:
            raise ValueError(f"compare_exchange_strong on {self.name!r}: failure order "
                             f"{fail!r} is not one of {sorted(_LOAD_ORDERS)}")
        k = self._point(success, "compare_exchange_strong", _ALL_ORDERS)
        if self._v == expected:
            if k is not None:
                self._edges(k, success, True, True)
            self._v = self._wrap(desired)
            return True, expected
        if k is not None:
            self._edges(k, fail, True, False)
        return False, self._v

    compare_exchange_weak = compare_exchange_strong  # no spurious failures are modelled

    def peek(self) -> Any:
        """The value, for checks after a run (no scheduling point, no edge)."""
        return self._v


def _failure_order(success: str) -> str:
    """C++'s default failure order for a compare-exchange given only the success order."""
    return {"acq_rel": "acquire", "release": "relaxed"}.get(success, success)
