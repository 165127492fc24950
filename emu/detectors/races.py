"""Data-race detectors over instrumented shared state: happens-before (FastTrack) and lockset.

Happens-before edges: a release (mutex or semaphore give, queue send, notify, event-group set,
portMUX exit) to the next acquire of the same object (take, receive, notify take, wait, portMUX
enter); task creation, parent to child. A task's critical section and the interrupts of its own
core are ordered too (interrupts are off in it), but never those of the other core.
"""

from __future__ import annotations

from typing import Any

from emu.detectors.base import Detector

__all__ = ["HappensBefore", "Lockset"]

_EXCLUSIVE, _SHARED, _SHARED_MOD, _REPORTED = range(4)


def _is_mux(obj: Any) -> bool:
    return getattr(obj, "kind", None) == "portmux"


def _core_actor(k: Any, core: int) -> Any:
    """The actor running on ``core`` now: its ISR pseudo-task in an interrupt, else its task."""
    a = k.actor
    if a is not None and a.core == core:
        return a
    c = k.cores[core]
    return c.isr_actor if c.in_isr else c.current  # an ISR granted a mux it spun on


class _Var:
    """FastTrack state of one shared cell: last write epoch, last read epoch or read clock."""

    __slots__ = ("w_tid", "w_clk", "w_site", "w_who", "r_tid", "r_clk", "r_site", "r_who",
                 "r_vc")

    def __init__(self) -> None:
        self.w_tid = 0
        self.w_clk = 0  # 0: never written
        self.w_site = ""
        self.w_who = ""
        self.r_tid = 0
        self.r_clk = 0  # 0: no read epoch
        self.r_site = ""
        self.r_who = ""
        self.r_vc: dict[int, tuple[int, str, str]] | None = None


def _who(actor: Any) -> str:
    return f"'{actor.name}' (core {actor.core})"


class HappensBefore(Detector):
    """Data races by happens-before: vector clocks per task and sync object, FastTrack epochs.

    A race is two accesses to one cell, at least one a write, from different actors (tasks or a
    core's ISRs) with no happens-before path between them. Each pair of sites is reported once
    per run, as kind "race" with both call sites.
    """

    name = "race"
    kinds = ("race",)

    def reset(self) -> None:
        self.clocks: dict[int, dict[int, int]] = {}
        self.objs: dict[Any, dict[int, int]] = {}
        self.vars: dict[Any, _Var] = {}
        self.seen: set[tuple[int, str, str]] = set()

    def _clock(self, actor: Any) -> dict[int, int]:
        c = self.clocks.get(actor.id)
        if c is None:
            c = self.clocks[actor.id] = {actor.id: 1}
        return c

    # -------------------------------------------------------------- edges

    def _release(self, actor: Any, key: Any) -> None:
        c = self._clock(actor)
        lk = self.objs.get(key)
        if lk is None:
            self.objs[key] = dict(c)
        else:
            for t, v in c.items():
                if v > lk.get(t, 0):
                    lk[t] = v
        c[actor.id] += 1

    def _acquire(self, actor: Any, key: Any) -> None:
        lk = self.objs.get(key)
        if lk is None:
            return
        c = self._clock(actor)
        for t, v in lk.items():
            if v > c.get(t, 0):
                c[t] = v

    def task_create(self, t_ns: int, task: Any, parent: Any) -> None:
        if parent is None:
            self.clocks[task.id] = {task.id: 1}
            return
        pc = self._clock(parent)
        c = dict(pc)
        c[task.id] = c.get(task.id, 0) + 1
        self.clocks[task.id] = c
        pc[parent.id] += 1

    def sync(self, t_ns: int, actor: Any, obj: Any, release: bool) -> None:
        if actor is None or _is_mux(obj):
            return  # portMUX edges come with crit(), which names the right core
        if release:
            self._release(actor, obj)
        else:
            self._acquire(actor, obj)

    def crit(self, t_ns: int, core: int, mux: Any, enter: bool, spin_ns: int) -> None:
        a = _core_actor(self.k, core)
        if a is None:
            return
        if enter:
            self._acquire(a, mux)
            self._acquire(a, ("intr", core))
        else:
            self._release(a, mux)
            self._release(a, ("intr", core))

    def isr(self, t_ns: int, core: int, name: str, enter: bool) -> None:
        a = self.k.cores[core].isr_actor
        if enter:
            self._acquire(a, ("intr", core))
        else:
            self._release(a, ("intr", core))

    # -------------------------------------------------------------- accesses

    def access(self, t_ns: int, actor: Any, cell: Any, write: bool, site: str) -> None:
        if actor is None:
            return
        v = self.vars.get(cell)
        if v is None:
            v = self.vars[cell] = _Var()
        tid = actor.id
        c = self.clocks.get(tid)
        if c is None:
            c = self._clock(actor)
        now = c[tid]
        if write:
            if v.w_clk == now and v.w_tid == tid:
                return
            if v.w_clk and v.w_clk > c.get(v.w_tid, 0):
                self._race(cell, "write", v.w_who, v.w_site, "write", actor, site)
            rvc = v.r_vc
            if rvc is None:
                if v.r_clk and v.r_clk > c.get(v.r_tid, 0):
                    self._race(cell, "read", v.r_who, v.r_site, "write", actor, site)
            else:
                for u, (clk, s, who) in rvc.items():
                    if clk > c.get(u, 0):
                        self._race(cell, "read", who, s, "write", actor, site)
                v.r_vc = None
                v.r_clk = 0
            v.w_tid, v.w_clk, v.w_site, v.w_who = tid, now, site, _who(actor)
            return
        rvc = v.r_vc
        if rvc is None and v.r_clk == now and v.r_tid == tid:
            return
        if v.w_clk and v.w_clk > c.get(v.w_tid, 0):
            self._race(cell, "write", v.w_who, v.w_site, "read", actor, site)
        if rvc is not None:
            rvc[tid] = (now, site, _who(actor))
        elif not v.r_clk or v.r_tid == tid or v.r_clk <= c.get(v.r_tid, 0):
            v.r_tid, v.r_clk, v.r_site, v.r_who = tid, now, site, _who(actor)
        else:
            v.r_vc = {v.r_tid: (v.r_clk, v.r_site, v.r_who), tid: (now, site, _who(actor))}

    def _race(self, cell: Any, op1: str, who1: str, site1: str, op2: str, actor: Any,
              site2: str) -> None:
        key = (id(cell), site1, site2)
        if key in self.seen:
            return
        self.seen.add(key)
        name = getattr(cell, "name", repr(cell))
        task1 = who1.split("'")[1] if "'" in who1 else who1
        self.emit("race", f"data race on '{name}': {op1} by {who1} at {site1} and {op2} by "
                  f"{_who(actor)} at {site2}, with no lock, semaphore, queue, notification or "
                  f"task creation ordering them", severity="error",
                  tasks=(task1, actor.name), sites=(site1, site2), cell=name,
                  ops=(op1, op2))


def _verb(write: bool) -> str:
    return "wrote" if write else "read"


class Lockset(Detector):
    """Eraser's lockset discipline: warn when a cell written by several actors has no common lock.

    A cell starts exclusive to its first actor (initialisation needs no lock); once a second
    actor touches it, the candidate set is the intersection of the locks held at each access
    (mutexes held, the core's portMUX, and "interrupts off" on that core, which ISRs of the
    core also imply). Reported as warnings of kind "lockset", once per cell: a hand-off through
    a semaphore or queue is correct yet lock-free, so this is a prediction, not a proof.
    """

    name = "lockset"
    kinds = ("lockset",)

    def reset(self) -> None:
        # cell -> [state, owner id, candidate locks, last site, last actor name, last verb]
        self.state: dict[Any, list[Any]] = {}

    def _locks(self, actor: Any) -> frozenset[Any]:
        k = self.k
        held = k.locks_held(actor)
        core = actor.core
        if actor.is_isr or (core is not None and k.cores[core].crit):
            return frozenset(held) | {("intr", core)}
        return frozenset(held) if held else frozenset()

    def access(self, t_ns: int, actor: Any, cell: Any, write: bool, site: str) -> None:
        if actor is None:
            return
        st = self.state.get(cell)
        if st is None:
            self.state[cell] = [_EXCLUSIVE, actor.id, None, site, actor.name, _verb(write)]
            return
        state = st[0]
        if state == _REPORTED:
            return
        if state == _EXCLUSIVE:
            if st[1] == actor.id:
                st[3], st[4], st[5] = site, actor.name, _verb(write)
                return
            st[2] = self._locks(actor)
            state = _SHARED_MOD if write else _SHARED
        else:
            st[2] = st[2] & self._locks(actor)
            if write:
                state = _SHARED_MOD
        st[0] = state
        if state == _SHARED_MOD and not st[2]:
            name = getattr(cell, "name", repr(cell))
            self.emit("lockset", f"'{name}' is shared and written with no common lock: "
                      f"'{st[4]}' {st[5]} it at {st[3]}, then '{actor.name}' {_verb(write)} "
                      f"it at {site} holding {self._describe(self._locks(actor))}",
                      severity="warning", tasks=(st[4], actor.name), sites=(st[3], site),
                      cell=name)
            st[0] = _REPORTED
        st[3], st[4], st[5] = site, actor.name, _verb(write)

    @staticmethod
    def _describe(locks: frozenset[Any]) -> str:
        if not locks:
            return "no lock"
        names = sorted(f"interrupts off on core {x[1]}" if isinstance(x, tuple)
                       else getattr(x, "name", repr(x)) for x in locks)
        return ", ".join(names)
