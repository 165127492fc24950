"""Lock detectors: lock-order cycles (lockdep), wait-for deadlocks, unbounded priority inversion."""

from __future__ import annotations

from typing import Any

from emu.detectors.base import Detector, port_site

__all__ = ["Lockdep", "PriorityInversion", "WaitForDeadlock", "lock_class", "lockdep_set_class"]

_MUTEX_KINDS = ("mutex", "recursive_mutex")
_LOCKLIKE_KINDS = ("mutex", "recursive_mutex", "binary")
_CLASSABLE_KINDS = ("mutex", "recursive_mutex", "portmux")


def _is_mutex(obj: Any) -> bool:
    return getattr(obj, "kind", None) in _MUTEX_KINDS


def lockdep_set_class(lock: Any, name: str) -> Any:
    """Put ``lock`` in the lock class ``name`` (Linux's ``lockdep_set_class``); returns the lock.

    Lockdep tracks each lock instance on its own unless it is given a class: every lock given
    one class name counts as one lock in the order graph, and holding one of them while taking
    another is reported as recursive locking. Name the class right after creating the lock.
    """
    kind = getattr(lock, "kind", None)
    if kind not in _CLASSABLE_KINDS:
        raise TypeError(f"lockdep_set_class: {lock!r} is not a mutex, recursive mutex or "
                        f"portMUX (lockdep tracks only those)")
    if not isinstance(name, str) or not name:
        raise ValueError(f"lockdep_set_class: the class name must be a non-empty string, "
                         f"not {name!r}")
    lock.lock_class = name
    return lock


def lock_class(obj: Any) -> str:
    """A lock's class: the name given with :func:`lockdep_set_class`, else kind@creation-site."""
    return getattr(obj, "lock_class", None) or f"{obj.kind}@{obj.site}"


class _Node:
    """A node of the lock-order graph: one lock instance, or every lock of a named class."""

    __slots__ = ("cls",)

    def __init__(self, cls: str) -> None:
        self.cls = cls


class Lockdep(Detector):
    """Lock-order cycles between lock instances (mutexes and portMUXes), as TSan's detector.

    Each acquisition (or blocked attempt) of lock B while holding A adds the edge A -> B; an edge
    closing a cycle is reported as "lock_order" with the acquisition sites of every edge, so an
    AB/BA inversion is found in a run where it did not deadlock. Locks are nodes one instance
    each, so several locks created at one site (a wrapper class's constructor) may nest in a
    consistent order; their class (kind@creation-site) is a summary in the report. Locks named
    into one class with :func:`lockdep_set_class` are one node (Linux lockdep's semantics), and
    holding one while taking another is "lock_recursion", as is blocking on a non-recursive
    mutex the task already holds.
    """

    name = "lockdep"
    kinds = ("lock_order", "lock_recursion")

    def reset(self) -> None:
        self.node_of: dict[Any, _Node] = {}  # lock instance -> its node
        self.classes: dict[str, _Node] = {}  # named class -> its node
        self.labels: dict[Any, str] = {}  # lock instance -> how reports name it
        self.n_named: dict[str, int] = {}  # describe() text -> instances seen with it
        # A -> B -> (task, site, A's instance label, B's instance label) of the first A-then-B
        self.edges: dict[_Node, dict[_Node, tuple[str, str, str, str]]] = {}
        self.reported: set[Any] = set()

    def _node(self, obj: Any) -> _Node:
        """``obj``'s node: its own, or its named class's (fixed when lockdep first sees it)."""
        n = self.node_of.get(obj)
        if n is None:
            name = getattr(obj, "lock_class", None)
            if name is None:
                n = _Node(f"{obj.kind}@{obj.site}")
            else:
                n = self.classes.get(name)
                if n is None:
                    n = self.classes[name] = _Node(name)
            self.node_of[obj] = n
        return n

    def _label(self, obj: Any) -> str:
        """``obj.describe()``, with ``#n`` for the n-th instance lockdep saw with that text."""
        lab = self.labels.get(obj)
        if lab is None:
            text = obj.describe()
            n = self.n_named[text] = self.n_named.get(text, 0) + 1
            lab = text if n == 1 else f"{text} #{n}"
            name = getattr(obj, "lock_class", None)
            if name is not None:
                lab += f" (class '{name}')"
            self.labels[obj] = lab
        return lab

    def _acquire(self, actor: Any, obj: Any, held: list[Any]) -> None:
        if not held:
            return
        b = self._node(obj)
        site = None
        for h in held:
            if h is obj:
                if obj.kind == "mutex":
                    site = site or port_site(2)
                    self._recursion(actor, obj, h, site, same=True)
                continue
            a = self._node(h)
            if a is b:
                site = site or port_site(2)
                self._recursion(actor, obj, h, site, same=False)
                continue
            out = self.edges.get(a)
            if out is None:
                out = self.edges[a] = {}
            elif b in out:
                continue
            site = site or port_site(2)
            out[b] = (actor.name, site, self._label(h), self._label(obj))
            path = self._path(b, a)
            if path is not None:
                self._cycle([a, *path])

    def _recursion(self, actor: Any, obj: Any, h: Any, site: str, same: bool) -> None:
        key = ("instance", obj) if same else ("class", self._node(obj))
        if key in self.reported:
            return
        self.reported.add(key)
        if same:
            what = (f"task '{actor.name}' takes {self._label(obj)} at {site} while holding it "
                    f"(recursive locking of a non-recursive mutex)")
        else:
            what = (f"task '{actor.name}' takes {self._label(obj)} at {site} while holding "
                    f"{self._label(h)} of the same class (possible recursive locking)")
        self.emit("lock_recursion", what, severity="error", tasks=(actor.name,), sites=(site,),
                  lock_class=lock_class(obj))

    def _path(self, src: _Node, dst: _Node) -> list[_Node] | None:
        """A path of nodes src ... dst in the order graph (without dst's edge to src), or None."""
        stack = [(src, [src])]
        seen = {src}
        while stack:
            node, path = stack.pop()
            if node is dst:
                return path
            for nxt in self.edges.get(node, ()):
                if nxt not in seen:
                    seen.add(nxt)
                    stack.append((nxt, path + [nxt]))
        return None

    def _cycle(self, cycle: list[_Node]) -> None:
        # cycle = [a, b, ..., a]: edges cycle[i] -> cycle[i+1]
        edges = [(x, y, self.edges[x][y]) for x, y in zip(cycle, cycle[1:], strict=False)]
        key = frozenset(cycle)  # once per set of locks (a wrapper's edges share one site)
        if key in self.reported:
            return
        self.reported.add(key)
        steps = []
        tasks = []
        sites = []
        locks = []
        for _x, _y, (task, site, held, taken) in edges:
            steps.append(f"'{task}' takes {taken} at {site} while holding {held}")
            tasks.append(task)
            sites.append(site)
            locks.append(held)
        classes = [x.cls for x in cycle[:-1]]
        shared = {c: classes.count(c) for c in classes if classes.count(c) > 1}
        note = "".join(f"; {n} of these locks are instances of one class, {c}"
                       for c, n in shared.items())
        self.emit("lock_order", "lock order inversion (possible deadlock): " + "; ".join(steps)
                  + note, severity="error", tasks=tuple(dict.fromkeys(tasks)),
                  sites=tuple(sites), cycle=locks, classes=classes)

    def sync(self, t_ns: int, actor: Any, obj: Any, release: bool) -> None:
        if release or actor is None or not _is_mutex(obj) or actor.is_isr:
            return
        held = actor.held
        if len(held) > 1 or self.k.cores[actor.core].crit_muxes:
            self._acquire(actor, obj, [h for h in self.k.locks_held(actor) if h is not obj])

    def task_state(self, t_ns: int, task: Any, state: str, reason: str | None, obj: Any) -> None:
        if state == "blocked" and reason == "take" and _is_mutex(obj) and task.held:
            self._acquire(task, obj, list(task.held))

    def crit(self, t_ns: int, core: int, mux: Any, enter: bool, spin_ns: int) -> None:
        if not enter:
            return
        k = self.k
        c = k.cores[core]
        a = k.actor
        if a is None or a.core != core:
            a = c.current
        held = [m for m in c.crit_muxes if m is not mux]
        if not a.is_isr:
            held = list(a.held) + held
        if held:
            self._acquire(a, mux, held)


class WaitForDeadlock(Detector):
    """A cycle of tasks each waiting for ever on a mutex the next one holds: a deadlock.

    Found the moment the cycle closes (the kernel's own "every task blocked for ever" comes
    only when nothing else can run), with the site where each task blocked.
    """

    name = "deadlock"
    kinds = ("deadlock",)

    def reset(self) -> None:
        self.blocked_at: dict[int, str] = {}

    def task_state(self, t_ns: int, task: Any, state: str, reason: str | None, obj: Any) -> None:
        if state != "blocked" or reason != "take" or not _is_mutex(obj) or not task.forever:
            return
        self.blocked_at[task.id] = port_site(2)
        chain = [(task, obj)]
        seen = {task.id}
        cur = obj.holder
        while cur is not None:
            if cur is task:
                self._report(chain)
                return
            if cur.id in seen:
                return
            w = cur.wait_obj
            if cur.state != "blocked" or cur.wait_reason != "take" or not _is_mutex(w) \
                    or not cur.forever:
                return
            seen.add(cur.id)
            chain.append((cur, w))
            cur = w.holder

    def _report(self, chain: list[tuple[Any, Any]]) -> None:
        parts = []
        for t, m in chain:
            parts.append(f"'{t.name}' waits at {self.blocked_at.get(t.id, '?')} for "
                         f"{m.describe()} held by '{m.holder.name}'")
        self.emit("deadlock", "deadlock (wait-for cycle): " + "; ".join(parts),
                  severity="failure", tasks=tuple(t.name for t, _ in chain),
                  sites=tuple(self.blocked_at.get(t.id, "?") for t, _ in chain))


class _Wait:
    __slots__ = ("obj", "since", "total", "inv_since", "site", "culprit", "timer")

    def __init__(self, obj: Any, since: int, site: str) -> None:
        self.obj = obj
        self.since = since
        self.total = 0
        self.inv_since: int | None = None
        self.site = site
        self.culprit: Any = None
        self.timer: Any = None


class PriorityInversion(Detector):
    """A high-priority task kept waiting on a lock by an unrelated lower-priority task.

    While task H waits on a mutex or binary semaphore held by task L (for a binary semaphore:
    the last task that took it), time counts as inversion whenever L is ready but not running
    and a task M of lower priority than H, other than L, runs on a core L may use. Mutex
    priority inheritance prevents this; a binary semaphore does not. Reported as
    "priority_inversion" once the inversion of one wait exceeds ``threshold_ms``.
    """

    name = "priority_inversion"
    kinds = ("priority_inversion",)

    def __init__(self, threshold_ms: float = 10.0) -> None:
        super().__init__()
        self.threshold_ms = threshold_ms
        self.threshold_ns = int(threshold_ms * 1e6)

    def options(self) -> dict[str, Any]:
        return {"threshold_ms": self.threshold_ms}

    def reset(self) -> None:
        self.waits: dict[Any, _Wait] = {}
        self.owner: dict[Any, Any] = {}

    def api(self, t_ns: int, actor: Any, op: str, obj: Any, ok: bool, value: Any) -> None:
        if getattr(obj, "kind", None) != "binary" or not ok:
            return
        if op == "take":
            self.owner[obj] = actor
        elif op == "give":
            self.owner.pop(obj, None)

    def _holder(self, obj: Any) -> Any:
        if _is_mutex(obj):
            return obj.holder
        return self.owner.get(obj)

    def task_state(self, t_ns: int, task: Any, state: str, reason: str | None, obj: Any) -> None:
        if state == "blocked" and reason == "take" and \
                getattr(obj, "kind", None) in _LOCKLIKE_KINDS:
            self.waits[task] = _Wait(obj, t_ns, port_site(2))
        elif task in self.waits and state != "blocked":
            self._close(self.waits.pop(task), t_ns)
        if self.waits:
            self._update(t_ns)

    def switch(self, t_ns: int, core: int, prev: Any, nxt: Any) -> None:
        if self.waits:
            self._update(t_ns)

    def _culprit(self, high: Any, w: _Wait) -> Any:
        low = self._holder(w.obj)
        if low is None or low.is_isr or low.state != "ready" or low.prio >= high.prio:
            return None
        for c in self.k.cores:
            if low.affinity is not None and low.affinity != c.id:
                continue
            m = c.current
            if m is not low and m is not high and not m.is_idle and m.prio < high.prio:
                return m
        return None

    def _update(self, now: int) -> None:
        for high, w in self.waits.items():
            m = self._culprit(high, w)
            if m is not None and w.inv_since is None:
                w.inv_since = now
                w.culprit = m
                left = self.threshold_ns - w.total
                w.timer = self.k.call_at(now + left + 1, self._deadline, high)
            elif m is None and w.inv_since is not None:
                self._close(w, now, reopen=True)

    def _close(self, w: _Wait, now: int, reopen: bool = False) -> None:
        if w.inv_since is not None:
            w.total += now - w.inv_since
            w.inv_since = None
            if w.timer is not None:
                w.timer.cancel()
                w.timer = None

    def _deadline(self, high: Any) -> None:
        w = self.waits.get(high)
        if w is None or w.inv_since is None:
            return
        total = w.total + self.k.now_ns - w.inv_since
        if total < self.threshold_ns:
            return
        low = self._holder(w.obj)
        m = w.culprit
        self.emit("priority_inversion",
                  f"priority inversion: '{high.name}' (priority {high.prio}) waits at {w.site} "
                  f"for {w.obj.describe()} held by '{low.name if low else '?'}' (priority "
                  f"{low.prio if low else '?'}), which cannot run while '{m.name}' (priority "
                  f"{m.prio}) runs: {total / 1e6:.3f} ms > {self.threshold_ms} ms",
                  severity="error", tasks=(high.name, low.name if low else "?", m.name),
                  sites=(w.site,), task=high.name, core=high.last_core)
        w.inv_since = None
        w.total = -(1 << 62)  # once per wait
