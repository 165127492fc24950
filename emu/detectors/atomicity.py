"""Atomicity violations: a read-modify-write of a shared object split over two critical sections.

Happens-before cannot see these: every access is inside the lock, so no two accesses race. In
the spirit of AVIO (access-interleaving invariants) and Velodrome (atomicity by conflict
serializability), this detector looks for the unserializable pattern

    task A, section 1 of mux M:  read object O          (e.g. PoseBus.get)
    task A, section 2 of mux M:  write O, not re-read   (e.g. PoseBus.update of what it read)

with a write of O by another actor B. If B's write landed between A's two sections it is lost
(A writes back a value computed from the stale read): reported as *observed*. If B writes O
elsewhere in the run and B can run in A's gap (B is an ISR, runs on the other core or is not
pinned, has at least A's priority on A's core, or A blocked in the gap), its write can land
there under another schedule: reported as *predicted*, so the hazard shows on the nominal
schedule. A lower-priority writer pinned to A's core cannot preempt A, so it is not predicted.
One object is the cells sharing a name prefix (``PoseBus.pose.x_mm`` and ``PoseBus.pose.yaw_rad``
are ``PoseBus.pose``). Only accesses inside portMUX critical sections count (a section is one
enter..exit of one mux by one actor); "section 2" is the actor's next section on the same mux
after a read-only one.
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


def can_run_in_gap(a: Any, b: Any, a_blocked: bool) -> bool:
    """Whether actor ``b`` can run between two critical sections of task ``a`` (see above)."""
    if a_blocked or getattr(b, "is_isr", False) or getattr(a, "is_isr", False):
        return True
    if a.affinity is None or b.affinity is None or a.affinity != b.affinity:
        return True
    return b.base_prio >= a.base_prio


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

    def __init__(self, predict: bool = True) -> None:
        super().__init__()
        self.predict = predict  # False: report only the interleavings the run showed

    def options(self) -> dict[str, Any]:
        return {"predict": self.predict}

    def reset(self) -> None:
        self.seq = 0
        self.stack: dict[int, list[tuple[Any, Any]]] = {}  # core -> [(actor, mux), ...]
        self.cur: dict[tuple[int, Any], _Section] = {}  # (actor id, mux) -> open section
        self.prev: dict[tuple[int, Any], _Section] = {}  # (actor id, mux) -> last closed one
        # object -> {actor id: (actor, (site, caller site), seq)} of each actor's last write
        self.writers: dict[str, dict[int, tuple[Any, tuple[str, str], int]]] = {}
        # object -> {(actor id, mux name, read site, write site): (actor, blocked in the gap)}
        self.splits: dict[str, dict[tuple[int, str, str, str], tuple[Any, bool]]] = {}
        self.blocked_seq: dict[int, int] = {}  # actor id -> seq of its last block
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

    def task_state(self, t_ns: int, task: Any, state: str, reason: str | None,
                   obj: Any) -> None:
        if state == "blocked":
            self.seq += 1
            self.blocked_seq[task.id] = self.seq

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
        ws[actor.id] = (actor, (site, caller_site(site)), self.seq)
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
                    skey = (actor.id, mname, prev.reads[obj], ws[actor.id][1][1])
                    blocked = self.blocked_seq.get(actor.id, -1) > prev.end_seq
                    splits = self.splits.setdefault(obj, {})
                    old = splits.get(skey)
                    splits[skey] = (actor, blocked or (old is not None and old[1]))
                    # observed: another actor wrote obj after the read section ended
                    for aid, (other, (_inner, wsite), wseq) in ws.items():
                        if aid != actor.id and wseq > prev.end_seq:
                            self._report(obj, skey, other.name, wsite, observed=True)
        self._predict(obj)

    def _predict(self, obj: str) -> None:
        splits = self.splits.get(obj)
        if not splits or not self.predict:
            return
        for aid, (other, (_inner, wsite), _seq) in self.writers.get(obj, {}).items():
            for skey, (a, blocked) in splits.items():
                if skey[0] != aid and can_run_in_gap(a, other, blocked):
                    self._report(obj, skey, other.name, wsite, observed=False)

    def _report(self, obj: str, skey: tuple[int, str, str, str], who: str, wsite: str,
                observed: bool) -> None:
        aid, mux, rsite, site = skey
        key = (obj, rsite, site, who)
        if key in self.reported:
            return
        self.reported.add(key)
        task = self.splits[obj][skey][0].name
        when = ("wrote it between them, and that write was lost" if observed else
                "also writes it and can run between them, and a write landing there would be "
                "lost")
        self.emit("atomicity",
                  f"atomicity violation on '{obj}': '{task}' reads it at {rsite} and writes it "
                  f"back at {site} in two critical sections of '{mux}' (a split "
                  f"read-modify-write); '{who}' at {wsite} {when}",
                  severity="error", tasks=(task, who), sites=(rsite, site, wsite), object=obj,
                  observed=observed)
