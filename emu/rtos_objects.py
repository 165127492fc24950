"""FreeRTOS kernel objects: wait lists, semaphores and mutexes, queues, event groups, portMUX.

Each object keeps its waiters highest priority first, FIFO among equals (as FreeRTOS event
lists do), and reports takes, gives, wakes and happens-before edges to the kernel's monitors.
"""

from __future__ import annotations

import copy
from typing import Any

from emu.kernel import ABORTED, Kernel, Task, caller_site, portMAX_DELAY

_IMMUTABLE = (int, float, bool, str, bytes, type(None), tuple, frozenset)


class WaitList:
    """Tasks blocked on one side of an object, highest priority first, FIFO among equals."""

    __slots__ = ("tasks",)

    def __init__(self) -> None:
        self.tasks: list[Task] = []

    def add(self, t: Task) -> None:
        ts = self.tasks
        if not ts:
            ts.append(t)
            return
        i = len(ts)
        prio = t.prio
        while i > 0 and ts[i - 1].prio < prio:
            i -= 1
        ts.insert(i, t)

    def remove(self, t: Task) -> bool:
        try:
            self.tasks.remove(t)
            return True
        except ValueError:
            return False

    def pop(self) -> Task | None:
        return self.tasks.pop(0) if self.tasks else None

    def __len__(self) -> int:
        return len(self.tasks)

    def __bool__(self) -> bool:
        return bool(self.tasks)


class KObject:
    """Common state of a kernel object: its kernel, name, creation site, deleted flag."""

    kind = "object"

    def __init__(self, k: Kernel, name: str | None, site: str) -> None:
        self.k = k
        self.site = site
        self.name = name or f"{self.kind}@{site}"
        self.deleted = False
        self.lock_class: str | None = None  # lockdep's class name (lockdep_set_class)
        self.static = False  # created with a ...CreateStatic variant
        self.qset: Any = None  # the queue set it is a member of (pxQueueSetContainer)

    def describe(self) -> str:
        return f"{self.kind} '{self.name}'"

    def __repr__(self) -> str:
        return f"<{self.describe()}>"

    def _alive(self, what: str) -> None:
        if self.deleted:
            self.k._misuse(f"{what}: use of deleted {self.describe()} (created at {self.site})")


class Semaphore(KObject):
    """Binary, counting, mutex and recursive-mutex semaphores (FreeRTOS semantics)."""

    def __init__(self, k: Kernel, kind: str, max_count: int, initial: int,
                 name: str | None = None, site: str | None = None) -> None:
        self.kind = kind
        super().__init__(k, name, site or caller_site(3))
        self.max_count = max_count
        self.count = initial
        self.holder: Task | None = None
        self.recursion = 0
        self.takers = WaitList()
        self.is_mutex = kind in ("mutex", "recursive_mutex")
        self._is_recursive = kind == "recursive_mutex"

    def _unwait(self, t: Task) -> None:
        self.takers.remove(t)

    def _after_timeout(self, t: Task) -> None:
        """vTaskPriorityDisinheritAfterTimeout: lower the holder to what the waiters still need."""
        if self.k._mon:
            self.k._api_event("timeout", self, False, self.count)
        h = self.holder
        if self.is_mutex and h is not None and len(h.held) == 1:
            need = max([w.prio for w in self.takers.tasks] + [h.base_prio])
            if need != h.prio:
                self.k._set_prio(h, need)

    def _holder_deleted(self, t: Task) -> None:
        """The holder was deleted while holding: the mutex stays taken (as in FreeRTOS)."""

    def take(self, ticks: int, recursive: bool = False) -> bool:
        k = self.k
        k.sched_point()
        if self.deleted:
            self._alive("xSemaphoreTake")
        if self.is_mutex and k._isr_core is not None:
            k._misuse(f"xSemaphoreTake on {self.describe()} from an ISR (mutexes are not "
                      f"ISR-safe)")
        me = k._cur
        if recursive:
            if self.kind != "recursive_mutex":
                k._misuse(f"xSemaphoreTakeRecursive on non-recursive {self.describe()}")
            if self.holder is me:
                self.recursion += 1
                if self.k._mon:
                    self.k._api_event("take", self, True, self.recursion)
                return True
        elif self._is_recursive:
            k._misuse(f"xSemaphoreTake on recursive {self.describe()}: use "
                      f"xSemaphoreTakeRecursive")
        if self.count > 0:  # uncontended: the first pass of the loop below
            self._acquire(me)
            return True
        left = ticks
        forever = ticks >= portMAX_DELAY
        deadline = 0 if forever else k.tick_now() + ticks
        while True:  # FreeRTOS's retry loop: a woken taker takes again when it runs
            if self.count > 0:
                self._acquire(me)
                return True
            if left == 0:
                if self.k._mon:
                    self.k._api_event("take", self, False, self.count)
                return False
            if self.is_mutex and self.holder is me:
                k._misuse(f"task '{me.name}' takes {self.describe()} it already holds "
                          f"(deadlock: FreeRTOS mutexes are not recursive)")
            k._check_may_block("xSemaphoreTake")
            if self.is_mutex and self.holder is not None and self.holder.prio < me.prio:
                k._set_prio(self.holder, me.prio)  # priority inheritance, holder only
            self.takers.add(me)
            if k.block("take", self, left, True) is ABORTED:
                left = 0  # xTaskAbortDelay: the timeout check says timed out
            elif not forever:
                left = max(0, deadline - k.tick_now())

    def _acquire(self, me: Task | None) -> None:
        self.count -= 1
        if self.is_mutex:
            self.holder = me
            self.recursion = 1
            if me is not None:
                me.held.append(self)
        if self.k._mon:
            self.k._api_event("take", self, True, self.count, sync=False)

    def give(self, recursive: bool = False, from_isr: bool = False) -> bool:
        k = self.k
        if not from_isr:
            k.sched_point()
        if self.deleted:
            self._alive("xSemaphoreGive")
        me = None
        if self.is_mutex and k._isr_core is not None:
            if self.holder is not None:  # xQueueGiveFromISR's only mutex check
                k._misuse(f"xSemaphoreGiveFromISR on {self.describe()} held by task "
                          f"'{self.holder.name}' (configASSERT: a mutex given from an ISR must "
                          f"have no holder)")
        elif self.is_mutex:
            me = k._cur  # k.actor outside an ISR
            if recursive != self._is_recursive:
                k._misuse(f"{'xSemaphoreGiveRecursive' if recursive else 'xSemaphoreGive'} "
                          f"on {self.describe()}")
            if self.holder is not me and not self._unheld_give(me, recursive):
                return False
        if self.is_mutex and me is not None and self.holder is me:
            self.recursion -= 1
            if self.recursion > 0:
                if self.k._mon:
                    self.k._api_event("give", self, True, self.recursion)
                return True
            self.holder = None
            me.held.remove(self)
            if me.prio != me.base_prio and not me.held:
                # disinherit when it holds no mutex; the yield it asks for waits for the end
                # of the give (FreeRTOS: one critical section, the waiter is woken first)
                k._set_prio(me, me.base_prio)
        elif self.count >= self.max_count:
            if self.k._mon:
                self.k._api_event("give", self, False, self.count)
            return False
        if k._mon:
            self.count += 1
            self.k._api_event("give", self, True, self.count, sync=True)
        else:
            self.count += 1
        if self.qset is not None:
            self.qset._member_ready(self)  # a set member wakes the set's reader, not takers
        else:
            takers = self.takers.tasks
            if takers:
                k.wake(takers.pop(0), True, self)  # it retries the take when it runs
        if not from_isr:
            me = k._cur
            if me is not None and me.core is not None and k.cores[me.core].yield_pending:
                k._maybe_yield()  # (it returns at once unless a yield is pending)
        return True

    def messages_waiting(self) -> int:
        """uxQueueMessagesWaiting: a semaphore's count is its queue's message count."""
        return self.count

    def spaces_available(self) -> int:
        return self.max_count - self.count

    def reset(self) -> None:
        """xQueueReset on a semaphore: the count (uxMessagesWaiting) becomes 0. For a mutex the
        reset also writes the queue pointers the mutex's fields share (pcTail is xMutexHolder,
        pcReadFrom uxRecursiveCallCount), both to NULL/0: nobody holds it, yet it is taken;
        the task that held it keeps any priority it inherited. Takers stay blocked."""
        k = self.k
        self.count = 0
        h = self.holder
        if self.is_mutex and h is not None:
            k.report("misuse", f"xQueueReset on {self.describe()} held by task '{h.name}': the "
                     f"reset clears the holder (FreeRTOS's shared queue fields) and leaves it "
                     f"taken by nobody", severity="warning", hazard="reset_held_mutex")
            if self in h.held:
                h.held.remove(self)
        self.holder = None
        self.recursion = 0
        if k._mon:
            k._api_event("reset", self, True, 0)

    def _unheld_give(self, me: Task | None, recursive: bool) -> bool:
        """A give by a task that is not the holder, as FreeRTOS treats it: True to go on as a
        plain give (nobody holds it), False to return pdFAIL; a panic where ESP-IDF asserts."""
        k = self.k
        who = f"task '{me.name}'" if me is not None else "?"
        if recursive:  # xQueueGiveMutexRecursive checks the holder and fails, no assert
            k.report("misuse", f"{who} gives {self.describe()} held by "
                     f"{self.holder.name if self.holder else 'nobody'}: xSemaphoreGiveRecursive "
                     f"returns pdFAIL", severity="warning")
            if k._mon:
                k._api_event("give", self, False, self.count)
            return False
        if self.holder is not None:  # xTaskPriorityDisinherit: configASSERT(pxTCB == current)
            k._misuse(f"{who} gives {self.describe()} held by {self.holder.name}")
        if self.count >= self.max_count:  # nobody holds it: the queue is full, pdFALSE
            k.report("misuse", f"{who} gives {self.describe()} held by nobody: xSemaphoreGive "
                     f"returns pdFALSE", severity="warning")
        return True

    def delete(self) -> None:
        """vSemaphoreDelete is vQueueDelete: no holder or waiter check on the chip. A holder
        that was deleted is fine; a live holder or waiters are use-after-free hazards (findings;
        the waiters stay blocked, a later give by the holder panics as a use of a deleted
        object)."""
        if self.deleted:
            self._alive("vSemaphoreDelete")
        _report_waiters(self, "vSemaphoreDelete", self.takers)
        h = self.holder
        if self.is_mutex and h is not None and h.state != "deleted":
            self.k.report("misuse", f"vSemaphoreDelete on {self.describe()} held by live task "
                          f"'{h.name}': its later xSemaphoreGive uses freed memory (undefined "
                          f"behaviour on the chip)", severity="error",
                          hazard="delete_held_mutex", sites=(self.site,))
        self.deleted = True


def _report_waiters(obj: KObject, what: str, *lists: WaitList) -> None:
    """A finding for deleting ``obj`` while tasks wait on it (they stay linked to freed memory:
    undefined behaviour on the chip; here they stay blocked until their timeout)."""
    names = [t.name for wl in lists for t in wl.tasks]
    if names:
        obj.k.report("misuse", f"{what} on {obj.describe()} with tasks waiting on it "
                     f"({', '.join(names)}): they stay blocked on freed memory (undefined "
                     f"behaviour on the chip)", severity="error", hazard="delete_with_waiters",
                     tasks=names, sites=(obj.site,))


def remaining(k: Kernel, ticks: int, deadline: int | None) -> int:
    """Ticks left of a wait that started with ``ticks`` and ends at tick ``deadline``."""
    if ticks >= portMAX_DELAY:
        return portMAX_DELAY
    if deadline is None:
        return ticks
    return max(0, deadline - k.tick_now())


def copy_item(item: Any, item_size: int, where: str, k: Kernel) -> Any:
    """Copy a queue item by value, as C's memcpy of ``item_size`` bytes does."""
    if isinstance(item, (bytearray, memoryview)):
        item = bytes(item)
    if isinstance(item, bytes):
        if item_size and len(item) != item_size:
            k._misuse(f"{where}: item of {len(item)} bytes into a queue of {item_size}-byte items")
        return item
    if isinstance(item, _IMMUTABLE):
        return item
    return copy.deepcopy(item)


class Queue(KObject):
    """A FreeRTOS queue of fixed length; items are copied in and out."""

    kind = "queue"

    def __init__(self, k: Kernel, length: int, item_size: int, name: str | None = None,
                 site: str | None = None) -> None:
        super().__init__(k, name, site or caller_site(3))
        if length <= 0:
            k._misuse(f"xQueueCreate with length {length}")
        self.length = length
        self.item_size = item_size
        self.items: list[Any] = []
        self.receivers = WaitList()
        self.senders = WaitList()

    def _unwait(self, t: Task) -> None:
        self.receivers.remove(t) or self.senders.remove(t)

    def _after_timeout(self, t: Task) -> None:
        if self.k._mon:
            self.k._api_event("timeout", self, False, len(self.items))

    def send(self, item: Any, ticks: int, front: bool = False, from_isr: bool = False) -> bool:
        k = self.k
        if not from_isr:
            k.sched_point()
        if self.deleted:
            self._alive("xQueueSend")
        item = copy_item(item, self.item_size, "xQueueSend", k)
        deadline = None
        while len(self.items) >= self.length:
            left = 0 if from_isr else remaining(k, ticks, deadline)
            if left == 0:
                if self.k._mon:
                    self.k._api_event("send", self, False, len(self.items))
                return False
            if deadline is None:
                deadline = k.tick_now() + ticks
            me = k._check_may_block("xQueueSend")
            self.senders.add(me)
            if k.block("send", self, left) is ABORTED:
                ticks, deadline = 0, k.tick_now()
        self._put(item, front)
        if not from_isr:
            k._maybe_yield()
        return True

    def _put(self, item: Any, front: bool) -> None:
        if front:
            self.items.insert(0, item)
        else:
            self.items.append(item)
        if self.k._mon:
            self.k._api_event("send", self, True, len(self.items), sync=True)
        if self.qset is not None:
            self.qset._member_ready(self)  # a set member wakes the set's reader, not receivers
            return
        w = self.receivers.pop()
        if w is not None:
            self.k.wake(w, True, self)

    def overwrite(self, item: Any, from_isr: bool = False) -> bool:
        k = self.k
        if not from_isr:
            k.sched_point()
        if self.deleted:
            self._alive("xQueueOverwrite")
        if self.length != 1:
            k._misuse(f"xQueueOverwrite on {self.describe()} of length {self.length} (only "
                      f"length-1 queues)")
        item = copy_item(item, self.item_size, "xQueueOverwrite", k)
        lost = len(self.items)
        self.items.clear()
        if lost:
            if self.k._mon:
                self.k._api_event("overwrite", self, True, lost)
            if self.qset is not None:  # the count did not change: the set is not notified
                self.items.append(item)
                if not from_isr:
                    k._maybe_yield()
                return True
        self._put(item, False)
        if not from_isr:
            k._maybe_yield()
        return True

    def peek_from_isr(self) -> tuple[bool, Any]:
        """xQueuePeekFromISR: the front item, left in the queue; wakes nobody."""
        k = self.k
        if self.deleted:
            self._alive("xQueuePeekFromISR")
        if not self.items:
            if k._mon:
                k._api_event("peek", self, False, 0)
            return False, None
        if k._mon:
            k._api_event("peek", self, True, len(self.items), sync=False)
        return True, copy_item(self.items[0], 0, "xQueuePeekFromISR", k)

    def messages_waiting(self) -> int:
        return len(self.items)

    def spaces_available(self) -> int:
        return self.length - len(self.items)

    def reset(self) -> None:
        """xQueueGenericReset: empty; one waiting sender is unblocked (it can now write),
        receivers stay blocked; the caller yields at the end if that sender outranks it."""
        k = self.k
        self.items.clear()
        if k._mon:
            k._api_event("reset", self, True, 0)
        w = self.senders.pop()
        if w is not None:
            k.wake(w, True, self)

    def receive(self, ticks: int, peek: bool = False, from_isr: bool = False) -> tuple[bool, Any]:
        k = self.k
        if not from_isr:
            k.sched_point()
        if self.deleted:
            self._alive("xQueueReceive")
        deadline = None
        while not self.items:
            left = 0 if from_isr else remaining(k, ticks, deadline)
            if left == 0:
                if self.k._mon:
                    self.k._api_event("peek" if peek else "receive", self, False, 0)
                return False, None
            if deadline is None:
                deadline = k.tick_now() + ticks
            me = k._check_may_block("xQueueReceive")
            self.receivers.add(me)
            if k.block("receive", self, left) is ABORTED:
                ticks, deadline = 0, k.tick_now()
        if peek:
            item = self.items[0]
            if self.k._mon:
                self.k._api_event("peek", self, True, len(self.items), sync=False)
            w = self.receivers.pop()  # a peek leaves the item: let the next receiver try
            if w is not None:
                k.wake(w, True, self)
                if not from_isr:
                    k._maybe_yield()
            return True, copy_item(item, 0, "xQueuePeek", k)
        item = self.items.pop(0)
        if self.k._mon:
            self.k._api_event("receive", self, True, len(self.items), sync=False)
        w = self.senders.pop()
        if w is not None:
            k.wake(w, True, self)
        if not from_isr:
            k._maybe_yield()
        return True, item

    def delete(self) -> None:
        if self.deleted:
            self._alive("vQueueDelete")
        _report_waiters(self, "vQueueDelete", self.receivers, self.senders)
        self.deleted = True


class EventGroup(KObject):
    """FreeRTOS event group (24 usable bits on ESP-IDF)."""

    kind = "event_group"
    BITS = 0x00FFFFFF

    def __init__(self, k: Kernel, name: str | None = None, site: str | None = None) -> None:
        super().__init__(k, name, site or caller_site(3))
        self.bits = 0
        self.waiters: list[tuple[Task, int, bool, bool]] = []

    def _unwait(self, t: Task) -> None:
        self.waiters = [w for w in self.waiters if w[0] is not t]

    def _after_timeout(self, t: Task) -> None:
        if self.k._mon:
            self.k._api_event("evt_wait", self, False, self.bits)

    @staticmethod
    def _met(bits: int, want: int, wait_all: bool) -> bool:
        return (bits & want) == want if wait_all else bool(bits & want)

    def set(self, bits: int, from_isr: bool = False) -> int:
        k = self.k
        if not from_isr:
            k.sched_point()
        if self.deleted:
            self._alive("xEventGroupSetBits")
        result = self._set_bits(bits)
        if not from_isr:
            k._maybe_yield()
        return result

    def _set_bits(self, bits: int) -> int:
        """Set ``bits`` and wake the waiters they satisfy, without yielding (the caller's API
        yields at its end, as xTaskResumeAll does in FreeRTOS)."""
        k = self.k
        self.bits |= bits & self.BITS
        if self.k._mon:
            self.k._api_event("evt_set", self, True, self.bits, sync=True)
        clear = 0
        keep = []
        woken = []
        for w in self.waiters:
            t, want, wait_all, clear_exit = w
            if self._met(self.bits, want, wait_all):
                woken.append((t, self.bits))
                if clear_exit:
                    clear |= want
            else:
                keep.append(w)
        self.waiters = keep
        for t, value in woken:
            k.wake(t, ("bits", value), self)
        self.bits &= ~clear
        return self.bits

    def clear(self, bits: int) -> int:
        self.k.sched_point()
        if self.deleted:
            self._alive("xEventGroupClearBits")
        before = self.bits
        self.bits &= ~bits
        if self.k._mon:
            self.k._api_event("evt_clear", self, True, self.bits)
        return before

    def wait(self, want: int, clear_exit: bool, wait_all: bool, ticks: int) -> int:
        k = self.k
        k.sched_point()
        if self.deleted:
            self._alive("xEventGroupWaitBits")
        if self._met(self.bits, want, wait_all):
            value = self.bits
            if clear_exit:
                self.bits &= ~want
            if self.k._mon:
                self.k._api_event("evt_wait", self, True, value, sync=False)
            return value
        if ticks == 0:
            if self.k._mon:
                self.k._api_event("evt_wait", self, False, self.bits)
            return self.bits
        me = k._check_may_block("xEventGroupWaitBits")
        self.waiters.append((me, want, wait_all, clear_exit))
        got = k.block("event", self, ticks)
        if got:
            if self.k._mon:
                self.k._api_event("evt_wait", self, True, got[1], sync=False)
            return got[1]
        return self.bits

    def sync(self, set_bits: int, want: int, ticks: int) -> int:
        """xEventGroupSync: set ``set_bits`` then wait for all of ``want``, clearing them.

        One scheduling point, then (FreeRTOS: with the scheduler suspended) read the bits, set,
        test and either return or join the waiters; a yield the set asked for comes after."""
        k = self.k
        k.sched_point()
        if self.deleted:
            self._alive("xEventGroupSync")
        original = self.bits
        self._set_bits(set_bits)
        if ((original | set_bits) & want) == want:
            value = original | set_bits
            self.bits &= ~want
            if k._mon:  # the last to arrive acquires what the others released before it
                k._api_event("evt_wait", self, True, value, sync=False)
            k._maybe_yield()
            return value
        if ticks == 0:
            if k._mon:
                k._api_event("evt_wait", self, False, self.bits)
            k._maybe_yield()
            return self.bits
        me = k._check_may_block("xEventGroupSync")
        self.waiters.append((me, want, True, True))
        got = k.block("event", self, ticks)
        if got:
            if k._mon:
                k._api_event("evt_wait", self, True, got[1], sync=False)
            return got[1]
        return self.bits

    def delete(self) -> None:
        """vEventGroupDelete: with the scheduler suspended, unblock every waiter (in the order
        they waited; they return 0), then xTaskResumeAll, which switches to a woken task of
        higher priority before the memory is freed and the call returns."""
        if self.deleted:
            self._alive("vEventGroupDelete")
        k = self.k
        k.sched_point()
        k.suspend_all()
        waiters, self.waiters = self.waiters, []
        for t, *_ in waiters:
            k.wake(t, ("bits", 0), self)  # eventUNBLOCKED_DUE_TO_BIT_SET with no bits
        k.resume_all()
        self.deleted = True


class PortMux:
    """An ESP-IDF spinlock (``portMUX_TYPE``): owned by a core, recursive on that core."""

    __slots__ = ("owner", "count", "spinners", "rewins", "deleted", "site", "name",
                 "lock_class")

    def __init__(self, site: str, name: str | None = None) -> None:
        self.owner: Any = None
        self.count = 0
        self.spinners: list[Any] = []
        self.rewins = 0  # times in a row a core took it back while the other core spun
        self.deleted = False
        self.site = site
        self.name = name or f"portMUX@{site}"
        self.lock_class: str | None = None  # lockdep's class name (lockdep_set_class)

    @property
    def kind(self) -> str:
        return "portmux"

    def describe(self) -> str:
        return self.name

    def __repr__(self) -> str:
        return f"<{self.name}>"

