"""FreeRTOS queue sets: one task blocks on several queues and semaphores at once.

A set is a queue of member handles: each item sent to a member queue (each give of a member
semaphore) posts the member's handle to the set and wakes the set's reader instead of the
member's own receivers, as ``prvNotifyQueueSetContainer`` does; ``xQueueSelectFromSet``
receives a handle, and the caller then reads that member with a zero timeout.
"""

from __future__ import annotations

from typing import Any

from emu.kernel import caller_site, current_kernel
from emu.rtos_objects import KObject, Queue


class QueueSet(Queue):
    """A queue set: a queue whose items are the handles of members that have data."""

    kind = "queue_set"

    def _member_ready(self, member: KObject) -> None:
        """prvNotifyQueueSetContainer: post ``member``; the set's length must cover every
        event its members can hold (configASSERT)."""
        if len(self.items) >= self.length:
            self.k._misuse(f"{self.describe()} of length {self.length} overflows: its members "
                           f"hold more events than it can (configASSERT in "
                           f"prvNotifyQueueSetContainer)")
        self._put(member, False)


def _waiting(member: Any) -> int:
    return member.messages_waiting()


def xQueueCreateSet(uxEventQueueLength: int) -> QueueSet:
    """A set able to hold ``uxEventQueueLength`` events (the sum of its members' lengths)."""
    return QueueSet(current_kernel(), uxEventQueueLength, 0, site=caller_site())


def xQueueAddToSet(xQueueOrSemaphore: Any, xQueueSet: QueueSet) -> int:
    """pdFAIL if the member is already in a set or is not empty, else pdPASS."""
    k = current_kernel()
    if xQueueOrSemaphore is None or xQueueSet is None:
        k._misuse("xQueueAddToSet: NULL handle")
    xQueueOrSemaphore._alive("xQueueAddToSet")
    xQueueSet._alive("xQueueAddToSet")
    if xQueueOrSemaphore.qset is not None or _waiting(xQueueOrSemaphore):
        return 0
    xQueueOrSemaphore.qset = xQueueSet
    return 1


def xQueueRemoveFromSet(xQueueOrSemaphore: Any, xQueueSet: QueueSet) -> int:
    """pdFAIL if the member is not in this set or is not empty, else pdPASS."""
    if xQueueOrSemaphore is None or xQueueSet is None:
        current_kernel()._misuse("xQueueRemoveFromSet: NULL handle")
    if xQueueOrSemaphore.qset is not xQueueSet or _waiting(xQueueOrSemaphore):
        return 0
    xQueueOrSemaphore.qset = None
    return 1


def xQueueSelectFromSet(xQueueSet: QueueSet, xTicksToWait: int) -> Any:
    """The handle of a member that has data, or None after ``xTicksToWait`` ticks."""
    if xQueueSet is None:
        current_kernel()._misuse("xQueueSelectFromSet: NULL handle")
    ok, member = xQueueSet.receive(xTicksToWait)
    return member if ok else None


def xQueueSelectFromSetFromISR(xQueueSet: QueueSet) -> Any:
    if xQueueSet is None:
        current_kernel()._misuse("xQueueSelectFromSetFromISR: NULL handle")
    ok, member = xQueueSet.receive(0, from_isr=True)
    return member if ok else None
