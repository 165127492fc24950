"""Atomicity violations: a read-modify-write of a shared object split over two critical sections.

Happens-before cannot see these: every access is inside the lock, so no two accesses race. In
the spirit of AVIO (access-interleaving invariants) and Velodrome (atomicity by conflict
serializability), this detector looks for the unserializable pattern

    task A, section 1 of mux M:  read object O          (e.g. PoseBus.get)
    task A, section 2 of mux M:  write O, not re-read   (e.g. PoseBus.update of what it read)

with a write of O by another actor B. If B's write landed between A's two sections it is lost
(A writes back a value computed from the stale read): reported as *observed*. If B writes O
elsewhere in the run, its write can land there under another schedule: reported as
*predicted*, so the hazard shows on the nominal schedule. One object is the cells sharing a
name prefix (``PoseBus.pose.x_mm`` and ``PoseBus.pose.yaw_rad`` are ``PoseBus.pose``). Only
accesses inside portMUX critical sections count (a section is one enter..exit of one mux by
one actor); "section 2" is the actor's next section on the same mux after a read-only one.
"""

from __future__ import annotations

import sys
from typing import Any

from emu.detectors.base import _EMU_DIR, Detector
from emu.kernel import short_path

__all__ = ["Atomicity", "object_of"]


def object_of(cell: Any) -> str:
    """The shared object a cell belongs to: its name up to the last dot (or the whole name)."""
    name = getattr(cell, "name", None) or repr(cell)
    head, dot, _ = name.rpartition(".")
    return head if dot else name


def caller_site(site: str) -> str:
    """The innermost port frame outside ``site``'s file: who called the accessor (e.g. the
    OdomService line calling PoseBus.update), or ``site`` itself if there is none."""
    file = site.rpartition(":")[0]
    f = sys._getframe(2)
    while f is not None:
        fn = f.f_code.co_filename
        if not fn.startswith(_EMU_DIR) and "greenlet" not in fn:
            name = short_path(fn)
            if name != file:
                return f"{name}:{f.f_lineno}"
        f = f.f_back
    return site


class _Section:
    """One critical section of one actor on one mux: the objects it read and wrote."""

    __slots__ = ("end_seq", "reads", "writes")

    def __init__(self) -> None:
        self.reads: dict[str, str] = {}  # object -> first read site
        self.writes: set[str] = set()
        self.end_seq = -1


class Atomicity(Detector):
    """Split read-modify-write of one object across two critical sections of the same mux."""

    name = "atomicity"
    kinds = ("atomicity",)

    def reset(self) -> None:
        self.seq = 0
        self.stack: dict[int, list[tuple[Any, Any]]] = {}  # core -> [(actor, mux), ...]
        self.cur: dict[tuple[int, Any], _Section] = {}  # (actor id, mux) -> open section
        self.prev: dict[tuple[int, Any], _Section] = {}  # (actor id, mux) -> last closed one
        # object -> {actor id: (name, site, seq)} of the last write by each actor
        self.writers: dict[str, dict[int, tuple[str, str, int]]] = {}
        # object -> [(actor id, name, mux name, read site, write site, read end seq)]
        self.splits: dict[str, list[tuple[int, str, str, str, str]]] = {}
        self.reported: set[tuple[str, str, str, str]] = set()

    # ------------------------------------------------------------------ sections

    def _actor(self, core: int) -> Any:
        k = self.k
        a = k.actor
        if a is not None and a.core == core:
            return a
        return k.cores[core].current

    def crit(self, t_ns: int, core: int, mux: Any, enter: bool, spin_ns: int) -> None:
        a = self._actor(core)
        if a is None:
            return
        stack = self.stack.setdefault(core, [])
        key = (a.id, mux)
        if enter:
            stack.append((a, mux))
            if key not in self.cur:
                self.cur[key] = _Section()
            return
        for i in range(len(stack) - 1, -1, -1):
            if stack[i][1] is mux:
                del stack[i]
                break
        sec = self.cur.pop(key, None)
        if sec is not None:
            self.seq += 1
            sec.end_seq = self.seq
            self.prev[key] = sec

    # ------------------------------------------------------------------ accesses

    def access(self, t_ns: int, actor: Any, cell: Any, write: bool, site: str) -> None:
        if actor is None or actor.core is None:
            return
        self.seq += 1
        obj = object_of(cell)
        stack = self.stack.get(actor.core)
        top = stack[-1] if stack else None
        if write:
            self._write(actor, obj, site, top)
            return
        if top is not None and top[0] is actor:
            sec = self.cur.get((actor.id, top[1]))
            if sec is not None and obj not in sec.reads:
                sec.reads[obj] = caller_site(site)

    def _write(self, actor: Any, obj: str, site: str, top: Any) -> None:
        ws = self.writers.setdefault(obj, {})
        where = (site, caller_site(site))
        ws[actor.id] = (actor.name, where, self.seq)
        site = where[1]
        if top is not None and top[0] is actor:
            mux = top[1]
            key = (actor.id, mux)
            sec = self.cur.get(key)
            prev = self.prev.get(key)
            if sec is not None and obj not in sec.writes:
                sec.writes.add(obj)
                if prev is not None and obj in prev.reads and obj not in sec.reads \
                        and obj not in prev.writes:
                    mname = getattr(mux, "name", repr(mux))
                    split = (actor.id, actor.name, mname, prev.reads[obj], site)
                    lst = self.splits.setdefault(obj, [])
                    if split not in lst:
                        lst.append(split)
                    # observed: another actor wrote obj after the read section ended
                    for aid, (who, (_inner, wsite), wseq) in ws.items():
                        if aid != actor.id and wseq > prev.end_seq:
                            self._report(obj, split, who, wsite, observed=True)
                    self._predict(obj)
                    return
        self._predict(obj)

    def _predict(self, obj: str) -> None:
        splits = self.splits.get(obj)
        if not splits:
            return
        for aid, (who, (_inner, wsite), _seq) in self.writers.get(obj, {}).items():
            for split in splits:
                if split[0] != aid:
                    self._report(obj, split, who, wsite, observed=False)

    def _report(self, obj: str, split: tuple[int, str, str, str, str], who: str, wsite: str,
                observed: bool) -> None:
        _aid, task, mux, rsite, site = split
        key = (obj, rsite, site, who)
        if key in self.reported:
            return
        self.reported.add(key)
        when = ("wrote it between them, and that write was lost" if observed else
                "also writes it, and a write landing between them would be lost")
        self.emit("atomicity",
                  f"atomicity violation on '{obj}': '{task}' reads it at {rsite} and writes it "
                  f"back at {site} in two critical sections of '{mux}' (a split "
                  f"read-modify-write); '{who}' at {wsite} {when}",
                  severity="error", tasks=(task, who), sites=(rsite, site, wsite), object=obj,
                  observed=observed)
