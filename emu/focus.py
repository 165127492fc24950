"""Where a concurrency bug can be: the scheduling points just before an operation on an object
that two or more tasks use (a shared cell, a semaphore, queue, notification, event group or
portMUX).

A hold anywhere else only moves a task that touches nothing another task touches, so PCT's
change points spent there are lost to the search (its bound divides by every choice point,
background tasks included). :class:`InteractionProfile` measures these points on one run (the
nominal one, as ``explore`` does); ``PCT(points=...)`` draws its change points among them.
"""

from __future__ import annotations

from typing import Any

from emu.hooks import Monitor

__all__ = ["InteractionProfile"]


class InteractionProfile(Monitor):
    """Watches one run: which "delay" choice indices precede an operation on a shared object."""

    def __init__(self) -> None:
        self.k: Any = None
        self._pending: dict[int, int] = {}  # task id -> the index its next delay choice gets
        self._before: dict[int, Any] = {}  # choice index -> object of the operation after it
        self._users: dict[Any, set[int]] = {}

    def on_start(self, kernel: Any) -> None:
        self.k = kernel

    def sched_point(self, t_ns: int, actor: Any, index: int) -> None:
        k = self.k
        if actor is None or actor.is_isr or actor.core is None or k.cores[actor.core].crit:
            return  # no delay choice is made here
        self._pending[actor.id] = k.n_choices

    def _op(self, actor: Any, obj: Any) -> None:
        if actor is None or obj is None:
            return
        try:
            users = self._users.get(obj)
        except TypeError:  # an unhashable object: not one the search can use
            return
        if users is None:
            users = self._users[obj] = set()
        users.add(actor.id)
        i = self._pending.pop(actor.id, None)
        if i is not None:
            self._before[i] = obj

    def access(self, t_ns: int, actor: Any, cell: Any, write: bool, site: str) -> None:
        self._op(actor, cell)

    def api(self, t_ns: int, actor: Any, op: str, obj: Any, ok: bool, value: Any) -> None:
        self._op(actor, obj)

    def crit(self, t_ns: int, core: int, mux: Any, enter: bool, spin_ns: int) -> None:
        if enter and self.k is not None:
            self._op(self.k.actor, mux)

    def points(self) -> tuple[int, ...]:
        """The choice indices before an operation on an object used by two or more tasks."""
        return tuple(sorted(i for i, obj in self._before.items()
                            if len(self._users.get(obj, ())) >= 2))
