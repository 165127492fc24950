"""FreeRTOS and ESP-IDF API with their C names, for ports that read like the firmware.

``from emu.freertos import *`` inside a task running on :class:`emu.Kernel`. Pointer
out-parameters of the C API (``pxPreviousWakeTime``, ``pulNotificationValue``,
``pxHigherPriorityTaskWoken``) take a one-element list (or any object with ``.value``).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from emu.kernel import caller_site as _site
from emu.kernel import (
    configMAX_PRIORITIES,
    configTICK_RATE_HZ,
    current_kernel,
    portMAX_DELAY,
    tskNO_AFFINITY,
)
from emu.queue_set import (
    xQueueAddToSet,
    xQueueCreateSet,
    xQueueRemoveFromSet,
    xQueueSelectFromSet,
    xQueueSelectFromSetFromISR,
)
from emu.rtos_objects import EventGroup, PortMux, Queue, Semaphore
from emu.stream_buffer import (
    vMessageBufferDelete,
    vStreamBufferDelete,
    xMessageBufferCreate,
    xMessageBufferCreateStatic,
    xMessageBufferIsEmpty,
    xMessageBufferIsFull,
    xMessageBufferNextLengthBytes,
    xMessageBufferReceive,
    xMessageBufferReceiveFromISR,
    xMessageBufferReset,
    xMessageBufferSend,
    xMessageBufferSendFromISR,
    xMessageBufferSpacesAvailable,
    xStreamBufferBytesAvailable,
    xStreamBufferCreate,
    xStreamBufferCreateStatic,
    xStreamBufferIsEmpty,
    xStreamBufferIsFull,
    xStreamBufferReceive,
    xStreamBufferReceiveFromISR,
    xStreamBufferReset,
    xStreamBufferSend,
    xStreamBufferSendFromISR,
    xStreamBufferSetTriggerLevel,
    xStreamBufferSpacesAvailable,
)
from emu.timers import (
    esp_timer_create,
    esp_timer_delete,
    esp_timer_get_time,
    esp_timer_is_active,
    esp_timer_start_once,
    esp_timer_start_periodic,
    esp_timer_stop,
    pcTimerGetName,
    pvTimerGetTimerID,
    uxTimerGetReloadMode,
    vTimerSetReloadMode,
    vTimerSetTimerID,
    xTimerChangePeriod,
    xTimerChangePeriodFromISR,
    xTimerCreate,
    xTimerCreateStatic,
    xTimerDelete,
    xTimerGetExpiryTime,
    xTimerGetPeriod,
    xTimerGetReloadMode,
    xTimerGetTimerDaemonTaskHandle,
    xTimerIsTimerActive,
    xTimerPendFunctionCall,
    xTimerPendFunctionCallFromISR,
    xTimerReset,
    xTimerResetFromISR,
    xTimerStart,
    xTimerStartFromISR,
    xTimerStop,
    xTimerStopFromISR,
)

pdTRUE = 1
pdFALSE = 0
pdPASS = 1
pdFAIL = 0
errQUEUE_FULL = 0
errQUEUE_EMPTY = 0
portTICK_PERIOD_MS = 1000 // configTICK_RATE_HZ
portNUM_PROCESSORS = 2
queueSEND_TO_BACK = 0
queueSEND_TO_FRONT = 1
queueOVERWRITE = 2
ESP_OK = 0
ESP_FAIL = -1
MALLOC_CAP_SPIRAM = 1 << 10
MALLOC_CAP_INTERNAL = 1 << 11
MALLOC_CAP_8BIT = 1 << 2

# eNotifyAction
eNoAction, eSetBits, eIncrement, eSetValueWithOverwrite, eSetValueWithoutOverwrite = range(5)
_NOT_WAITING, _WAITING, _RECEIVED = 0, 1, 2


_k = current_kernel  # the running kernel (an alias: one call less on every API call)


def _set_out(ref: Any, value: Any) -> None:
    if ref is None:
        return
    if isinstance(ref, list):
        ref[0] = value
    else:
        ref.value = value


def _get_ref(ref: Any) -> Any:
    return ref[0] if isinstance(ref, list) else ref.value


def pdMS_TO_TICKS(ms: float) -> int:
    """Milliseconds to ticks, truncating as the C macro does."""
    return int(ms) * configTICK_RATE_HZ // 1000


# ---------------------------------------------------------------------- tasks

def xTaskCreatePinnedToCore(pvTaskCode: Callable, pcName: str, usStackDepth: int,
                            pvParameters: Any, uxPriority: int, pxCreatedTask: Any,
                            xCoreID: int) -> int:
    """Create a task pinned to ``xCoreID`` (0, 1 or tskNO_AFFINITY); stack depth in bytes."""
    t = _k().create_task(pvTaskCode, pcName, usStackDepth, pvParameters, uxPriority,
                         xCoreID, _site())
    _set_out(pxCreatedTask, t)
    return pdPASS


def xTaskCreate(pvTaskCode: Callable, pcName: str, usStackDepth: int, pvParameters: Any,
                uxPriority: int, pxCreatedTask: Any = None) -> int:
    """Create a task with no core affinity."""
    t = _k().create_task(pvTaskCode, pcName, usStackDepth, pvParameters, uxPriority,
                         None, _site())
    _set_out(pxCreatedTask, t)
    return pdPASS


def xTaskCreatePinnedToCoreWithCaps(pvTaskCode: Callable, pcName: str, usStackDepth: int,
                                    pvParameters: Any, uxPriority: int, pxCreatedTask: Any,
                                    xCoreID: int, uxMemoryCaps: int) -> int:
    """Create a task whose stack lives in the memory ``uxMemoryCaps`` names (e.g. PSRAM)."""
    t = _k().create_task(pvTaskCode, pcName, usStackDepth, pvParameters, uxPriority,
                         xCoreID, _site())
    t.caps = "psram" if uxMemoryCaps & MALLOC_CAP_SPIRAM else "internal"
    t.extra["with_caps"] = True
    _set_out(pxCreatedTask, t)
    return pdPASS


def xTaskCreateStaticPinnedToCore(pvTaskCode: Callable, pcName: str, ulStackDepth: int,
                                  pvParameters: Any, uxPriority: int, puxStackBuffer: Any,
                                  pxTaskBuffer: Any, xCoreID: int) -> Any:
    """Create a task with caller-provided (static) stack and TCB; returns the handle."""
    t = _k().create_task(pvTaskCode, pcName, ulStackDepth, pvParameters, uxPriority,
                         xCoreID, _site())
    t.caps = "static"
    return t


def xTaskCreateStatic(pvTaskCode: Callable, pcName: str, ulStackDepth: int, pvParameters: Any,
                      uxPriority: int, puxStackBuffer: Any, pxTaskBuffer: Any) -> Any:
    """xTaskCreateStaticPinnedToCore with no affinity; returns the handle."""
    return xTaskCreateStaticPinnedToCore(pvTaskCode, pcName, ulStackDepth, pvParameters,
                                         uxPriority, puxStackBuffer, pxTaskBuffer,
                                         tskNO_AFFINITY)


def uxTaskGetNumberOfTasks() -> int:
    """Tasks the kernel manages: the two idle tasks, "Tmr Svc", and every task not deleted
    (ESP-IDF's ipc0/ipc1 tasks, and esp_timer until first used, are not modelled)."""
    return sum(1 for t in _k().tasks if t.state != "deleted")


taskSCHEDULER_SUSPENDED, taskSCHEDULER_NOT_STARTED, taskSCHEDULER_RUNNING = 0, 1, 2


def xTaskGetSchedulerState() -> int:
    """The calling core's scheduler state (ESP-IDF: per core)."""
    k = _k()
    a = k.actor
    if a is None or a.core is None:
        return taskSCHEDULER_NOT_STARTED
    return taskSCHEDULER_SUSPENDED if k.cores[a.core].sched_suspended else \
        taskSCHEDULER_RUNNING


def xTaskGetCoreID(xTask: Any) -> int:
    """The core a task is pinned to, or tskNO_AFFINITY (``None``: the caller)."""
    k = _k()
    t = xTask if xTask is not None else k.current_task
    return tskNO_AFFINITY if t.affinity is None else t.affinity


xTaskGetAffinity = xTaskGetCoreID


def xTaskAbortDelay(xTask: Any) -> int:
    """Force a blocked task out of its wait: its call returns as on a timeout; pdFAIL if the
    task was not blocked."""
    k = _k()
    k.sched_point()
    return pdPASS if k.abort_delay(xTask) else pdFAIL


def vTaskDelete(xTaskToDelete: Any) -> None:
    """Delete a task; ``None`` deletes the caller."""
    _k().delete_task(xTaskToDelete)


def vTaskDeleteWithCaps(xTaskToDelete: Any) -> None:
    """Delete a task created with the WithCaps variant."""
    k = _k()
    t = xTaskToDelete if xTaskToDelete is not None else k.current_task
    if t is not None and not t.extra.get("with_caps"):
        k._misuse(f"vTaskDeleteWithCaps on task '{t.name}' not created WithCaps")
    k.delete_task(xTaskToDelete)


def vTaskSuspend(xTaskToSuspend: Any) -> None:
    _k().suspend_task(xTaskToSuspend)


def vTaskResume(xTaskToResume: Any) -> None:
    _k().resume_task(xTaskToResume)


def xTaskResumeFromISR(xTaskToResume: Any) -> int:
    return pdTRUE if _k().resume_task(xTaskToResume) else pdFALSE


def vTaskPrioritySet(xTask: Any, uxNewPriority: int) -> None:
    """Set a task's base priority (an inherited priority is kept while it is higher)."""
    k = _k()
    k.sched_point()
    t = xTask if xTask is not None else k.current_task
    if not 0 <= uxNewPriority < configMAX_PRIORITIES:
        k._misuse(f"vTaskPrioritySet: priority {uxNewPriority} out of range")
    inherited = t.prio != t.base_prio
    t.base_prio = uxNewPriority
    if not inherited or uxNewPriority > t.prio:
        k.set_priority(t, uxNewPriority)


def uxTaskPriorityGet(xTask: Any) -> int:
    k = _k()
    t = xTask if xTask is not None else k.current_task
    return t.prio


def xTaskGetCurrentTaskHandle() -> Any:
    return _k().current_task


def pcTaskGetName(xTaskToQuery: Any) -> str:
    k = _k()
    t = xTaskToQuery if xTaskToQuery is not None else k.current_task
    return t.name


pcTaskGetTaskName = pcTaskGetName


def xPortGetCoreID() -> int:
    k = _k()
    a = k.actor
    if a is None:
        raise RuntimeError("xPortGetCoreID outside a task")
    return a.core


# eTaskState: the kernel's state names (eRunning == "running", ...), so a state compares
# equal to both the constant and the name
eRunning, eReady, eBlocked, eSuspended, eDeleted = "running", "ready", "blocked", \
    "suspended", "deleted"


def eTaskGetState(xTask: Any) -> str:
    """The task's state; a task woken while its core's scheduler is suspended is eBlocked
    until xTaskResumeAll (it waits on the pending-ready list)."""
    if xTask is None:
        xTask = _k().current_task
    return xTask.state


def taskYIELD() -> None:
    """Yield to another ready task of equal priority on this core."""
    k = _k()
    k.sched_point()
    t = k.current_task
    if t is None:
        return
    core = k.cores[t.core]
    if not k._can_preempt(core):
        return
    core.yield_pending = True
    k._maybe_yield()


portYIELD = taskYIELD


def vTaskDelay(xTicksToDelay: int) -> None:
    """Block for ``xTicksToDelay`` ticks, waking on a tick boundary (0 yields)."""
    k = _k()
    k.sched_point()
    if xTicksToDelay <= 0:
        taskYIELD()
        return
    ticks = int(xTicksToDelay)
    if ticks >= portMAX_DELAY:
        # vTaskDelay(portMAX_DELAY) is a finite delay of 0xFFFFFFFF ticks (only waits on
        # objects block for ever), but k.block reads portMAX_DELAY as "for ever": two parts
        k.block("delay", None, portMAX_DELAY - 1)
        ticks -= portMAX_DELAY - 1
    k.block("delay", None, ticks)


def xTaskDelayUntil(pxPreviousWakeTime: Any, xTimeIncrement: int) -> int:
    """Block until previous wake + increment; on overrun return pdFALSE without blocking."""
    k = _k()
    k.sched_point()
    now = k.tick_count
    prev = _get_ref(pxPreviousWakeTime)
    wake = (prev + xTimeIncrement) & 0xFFFFFFFF
    if now < prev:  # the tick count overflowed since prev
        should = wake < prev and wake > now
    else:
        should = wake < prev or wake > now
    _set_out(pxPreviousWakeTime, wake)
    if should:
        k.block("delay_until", None, (wake - now) & 0xFFFFFFFF)
        return pdTRUE
    k.event("overrun", task=k.current_task.name, wake=wake, tick=now)
    return pdFALSE


def vTaskDelayUntil(pxPreviousWakeTime: Any, xTimeIncrement: int) -> None:
    xTaskDelayUntil(pxPreviousWakeTime, xTimeIncrement)


def xTaskGetTickCount() -> int:
    return _k().tick_count


xTaskGetTickCountFromISR = xTaskGetTickCount


def vTaskSuspendAll() -> None:
    _k().suspend_all()


def xTaskResumeAll() -> int:
    return pdTRUE if _k().resume_all() else pdFALSE


# ---------------------------------------------------------------------- semaphores

def xSemaphoreCreateBinary() -> Semaphore:
    return Semaphore(_k(), "binary", 1, 0, site=_site())


def xSemaphoreCreateCounting(uxMaxCount: int, uxInitialCount: int) -> Semaphore:
    return Semaphore(_k(), "counting", uxMaxCount, uxInitialCount, site=_site())


def xSemaphoreCreateMutex() -> Semaphore:
    return Semaphore(_k(), "mutex", 1, 1, site=_site())


def xSemaphoreCreateRecursiveMutex() -> Semaphore:
    return Semaphore(_k(), "recursive_mutex", 1, 1, site=_site())


def _static(obj: Any, buf: Any, what: str) -> Any:
    if buf is None:
        obj.k._misuse(f"{what}: NULL static buffer")
    obj.static = True
    return obj


def xSemaphoreCreateBinaryStatic(pxSemaphoreBuffer: Any) -> Semaphore:
    return _static(Semaphore(_k(), "binary", 1, 0, site=_site()), pxSemaphoreBuffer,
                   "xSemaphoreCreateBinaryStatic")


def xSemaphoreCreateCountingStatic(uxMaxCount: int, uxInitialCount: int,
                                   pxSemaphoreBuffer: Any) -> Semaphore:
    return _static(Semaphore(_k(), "counting", uxMaxCount, uxInitialCount, site=_site()),
                   pxSemaphoreBuffer, "xSemaphoreCreateCountingStatic")


def xSemaphoreCreateMutexStatic(pxMutexBuffer: Any) -> Semaphore:
    return _static(Semaphore(_k(), "mutex", 1, 1, site=_site()), pxMutexBuffer,
                   "xSemaphoreCreateMutexStatic")


def xSemaphoreCreateRecursiveMutexStatic(pxMutexBuffer: Any) -> Semaphore:
    return _static(Semaphore(_k(), "recursive_mutex", 1, 1, site=_site()), pxMutexBuffer,
                   "xSemaphoreCreateRecursiveMutexStatic")


def xSemaphoreTake(xSemaphore: Semaphore, xBlockTime: int) -> int:
    if xSemaphore is None:
        _obj(xSemaphore, "xSemaphoreTake")
    return pdTRUE if xSemaphore.take(xBlockTime) else pdFALSE


def xSemaphoreGive(xSemaphore: Semaphore) -> int:
    if xSemaphore is None:
        _obj(xSemaphore, "xSemaphoreGive")
    return pdTRUE if xSemaphore.give() else pdFALSE


def xSemaphoreTakeRecursive(xMutex: Semaphore, xBlockTime: int) -> int:
    return pdTRUE if _obj(xMutex, "xSemaphoreTakeRecursive").take(xBlockTime, True) else pdFALSE


def xSemaphoreGiveRecursive(xMutex: Semaphore) -> int:
    return pdTRUE if _obj(xMutex, "xSemaphoreGiveRecursive").give(recursive=True) else pdFALSE


def xSemaphoreTakeFromISR(xSemaphore: Semaphore, pxHigherPriorityTaskWoken: Any = None) -> int:
    """xQueueReceiveFromISR on the semaphore: a mutex taken here gets no holder."""
    s = _obj(xSemaphore, "xSemaphoreTakeFromISR")
    if s.deleted:
        s._alive("xSemaphoreTakeFromISR")
    if s.count > 0:
        s._acquire(None)
        return pdTRUE
    if s.k._mon:
        s.k._api_event("take", s, False, 0)
    return pdFALSE


def xSemaphoreGiveFromISR(xSemaphore: Semaphore, pxHigherPriorityTaskWoken: Any = None) -> int:
    """xQueueGiveFromISR: pdFALSE if the count is at its maximum; a mutex must have no holder
    (configASSERT)."""
    s = _obj(xSemaphore, "xSemaphoreGiveFromISR")
    return _from_isr(s.k, pxHigherPriorityTaskWoken, lambda: s.give(from_isr=True))


def vSemaphoreDelete(xSemaphore: Semaphore) -> None:
    _obj(xSemaphore, "vSemaphoreDelete").delete()


def uxSemaphoreGetCount(xSemaphore: Semaphore) -> int:
    s = _obj(xSemaphore, "uxSemaphoreGetCount")
    s._alive("uxSemaphoreGetCount")
    return s.count


def xSemaphoreGetMutexHolder(xMutex: Semaphore) -> Any:
    s = _obj(xMutex, "xSemaphoreGetMutexHolder")
    s._alive("xSemaphoreGetMutexHolder")
    return s.holder


def _obj(o: Any, what: str) -> Any:
    if o is None:
        _k()._misuse(f"{what}: NULL handle")
    return o


def _from_isr(k: Any, woken_ref: Any, op: Callable[[], Any]) -> int:
    """Run a FromISR operation; set *pxHigherPriorityTaskWoken if it readied a higher task."""
    core = k._isr_core if k._isr_core is not None else (
        k.cores[k.current_task.core] if k.current_task is not None else None)
    before = core.yield_pending if core is not None else False
    if core is not None:
        core.yield_pending = False
    ok = op()
    if core is not None:
        woke = core.yield_pending
        core.yield_pending = before or woke
        if woke:
            _set_out(woken_ref, pdTRUE)
    return pdTRUE if ok else pdFALSE


def portYIELD_FROM_ISR(xHigherPriorityTaskWoken: Any = pdTRUE) -> None:
    """Request a context switch at the end of the ISR (applied when the handler returns)."""
    k = _k()
    if k._isr_core is not None and xHigherPriorityTaskWoken:
        k._isr_core.yield_pending = True


# ---------------------------------------------------------------------- queues

def xQueueCreate(uxQueueLength: int, uxItemSize: int) -> Queue:
    return Queue(_k(), uxQueueLength, uxItemSize, site=_site())


def xQueueCreateStatic(uxQueueLength: int, uxItemSize: int, pucQueueStorageBuffer: Any,
                       pxQueueBuffer: Any) -> Queue:
    """A queue in caller-provided memory (the storage may be NULL only for 0-byte items)."""
    q = Queue(_k(), uxQueueLength, uxItemSize, site=_site())
    if pucQueueStorageBuffer is None and uxItemSize:
        q.k._misuse("xQueueCreateStatic: NULL pucQueueStorageBuffer for items of "
                    f"{uxItemSize} bytes")
    return _static(q, pxQueueBuffer, "xQueueCreateStatic")


def xQueueSend(xQueue: Queue, pvItemToQueue: Any, xTicksToWait: int) -> int:
    return pdTRUE if _obj(xQueue, "xQueueSend").send(pvItemToQueue, xTicksToWait) else pdFALSE


xQueueSendToBack = xQueueSend


def xQueueSendToFront(xQueue: Queue, pvItemToQueue: Any, xTicksToWait: int) -> int:
    q = _obj(xQueue, "xQueueSendToFront")
    return pdTRUE if q.send(pvItemToQueue, xTicksToWait, front=True) else pdFALSE


def xQueueOverwrite(xQueue: Queue, pvItemToQueue: Any) -> int:
    return pdTRUE if _obj(xQueue, "xQueueOverwrite").overwrite(pvItemToQueue) else pdFALSE


def xQueueSendFromISR(xQueue: Queue, pvItemToQueue: Any,
                      pxHigherPriorityTaskWoken: Any = None) -> int:
    q = _obj(xQueue, "xQueueSendFromISR")
    return _from_isr(q.k, pxHigherPriorityTaskWoken,
                     lambda: q.send(pvItemToQueue, 0, from_isr=True))


xQueueSendToBackFromISR = xQueueSendFromISR


def xQueueSendToFrontFromISR(xQueue: Queue, pvItemToQueue: Any,
                             pxHigherPriorityTaskWoken: Any = None) -> int:
    q = _obj(xQueue, "xQueueSendToFrontFromISR")
    return _from_isr(q.k, pxHigherPriorityTaskWoken,
                     lambda: q.send(pvItemToQueue, 0, front=True, from_isr=True))


def xQueueOverwriteFromISR(xQueue: Queue, pvItemToQueue: Any,
                           pxHigherPriorityTaskWoken: Any = None) -> int:
    q = _obj(xQueue, "xQueueOverwriteFromISR")
    return _from_isr(q.k, pxHigherPriorityTaskWoken,
                     lambda: q.overwrite(pvItemToQueue, from_isr=True))


def xQueueReceive(xQueue: Queue, pvBuffer: Any, xTicksToWait: int) -> int:
    """Receive into ``pvBuffer`` (a one-element list) and return pdTRUE/pdFALSE."""
    ok, item = _obj(xQueue, "xQueueReceive").receive(xTicksToWait)
    if ok:
        _set_out(pvBuffer, item)
    return pdTRUE if ok else pdFALSE


def xQueuePeek(xQueue: Queue, pvBuffer: Any, xTicksToWait: int) -> int:
    ok, item = _obj(xQueue, "xQueuePeek").receive(xTicksToWait, peek=True)
    if ok:
        _set_out(pvBuffer, item)
    return pdTRUE if ok else pdFALSE


def xQueueReceiveFromISR(xQueue: Queue, pvBuffer: Any,
                         pxHigherPriorityTaskWoken: Any = None) -> int:
    q = _obj(xQueue, "xQueueReceiveFromISR")
    box: list = [None]

    def op() -> bool:
        ok, item = q.receive(0, from_isr=True)
        box[0] = item
        return ok
    r = _from_isr(q.k, pxHigherPriorityTaskWoken, op)
    if r:
        _set_out(pvBuffer, box[0])
    return r


def xQueuePeekFromISR(xQueue: Queue, pvBuffer: Any) -> int:
    """The front item without removing it; a semaphore cannot be peeked (configASSERT)."""
    q = _obj(xQueue, "xQueuePeekFromISR")
    if not isinstance(q, Queue):
        q.k._misuse(f"xQueuePeekFromISR on {q.describe()}: a semaphore cannot be peeked")
    ok, item = q.peek_from_isr()
    if ok:
        _set_out(pvBuffer, item)
    return pdTRUE if ok else pdFALSE


def uxQueueMessagesWaiting(xQueue: Queue) -> int:
    """Items in a queue; a semaphore's count (its handle is a queue handle)."""
    q = _obj(xQueue, "uxQueueMessagesWaiting")
    if q.deleted:
        q._alive("uxQueueMessagesWaiting")
    if q.__class__ is Queue:
        return len(q.items)
    return q.messages_waiting()


uxQueueMessagesWaitingFromISR = uxQueueMessagesWaiting


def uxQueueSpacesAvailable(xQueue: Queue) -> int:
    """Free slots of a queue; a semaphore's ``max - count``."""
    q = _obj(xQueue, "uxQueueSpacesAvailable")
    q._alive("uxQueueSpacesAvailable")
    return q.spaces_available()


def xQueueReset(xQueue: Queue) -> int:
    """Empty a queue (or set a semaphore's count to 0, see Semaphore.reset); pdPASS."""
    q = _obj(xQueue, "xQueueReset")
    q.k.sched_point()
    q._alive("xQueueReset")
    q.reset()
    q.k._maybe_yield()
    return pdPASS


def vQueueDelete(xQueue: Queue) -> None:
    _obj(xQueue, "vQueueDelete").delete()


def vQueueAddToRegistry(xQueue: Any, pcName: str) -> None:
    """Name a queue or semaphore (shown in traces and reports)."""
    xQueue.name = pcName


# ---------------------------------------------------------------------- task notifications

def _notify(k: Any, t: Any, value: int, action: int, prev_ref: Any = None) -> int:
    if t is None:
        k._misuse("xTaskNotify: NULL task handle")
    if t.state == "deleted":
        k._misuse(f"xTaskNotify to deleted task '{t.name}'")
    _set_out(prev_ref, t.notify_value)
    prev_state = t.notify_state
    t.notify_state = _RECEIVED
    result = pdPASS
    if action == eSetBits:
        t.notify_value = (t.notify_value | value) & 0xFFFFFFFF
    elif action == eIncrement:
        t.notify_value = (t.notify_value + 1) & 0xFFFFFFFF
    elif action == eSetValueWithOverwrite:
        t.notify_value = value & 0xFFFFFFFF
    elif action == eSetValueWithoutOverwrite:
        if prev_state != _RECEIVED:
            t.notify_value = value & 0xFFFFFFFF
        else:
            result = pdFAIL
    elif action != eNoAction:
        k._misuse(f"xTaskNotify: unknown eNotifyAction {action}")
    if k._mon:
        k._api_event("notify", t, bool(result), t.notify_value)
        for hook in k._h.sync:
            hook(k.now_ns, k.actor, ("notify", t), True)
    if prev_state == _WAITING and t.state == "blocked":
        k.wake(t, True, ("notify", t))
    return result


def xTaskNotifyGive(xTaskToNotify: Any) -> int:
    k = _k()
    k.sched_point()
    r = _notify(k, xTaskToNotify, 0, eIncrement)
    k._maybe_yield()
    return r


def vTaskNotifyGiveFromISR(xTaskToNotify: Any, pxHigherPriorityTaskWoken: Any = None) -> None:
    k = _k()
    _from_isr(k, pxHigherPriorityTaskWoken, lambda: _notify(k, xTaskToNotify, 0, eIncrement))


def xTaskNotify(xTaskToNotify: Any, ulValue: int, eAction: int) -> int:
    k = _k()
    k.sched_point()
    r = _notify(k, xTaskToNotify, ulValue, eAction)
    k._maybe_yield()
    return r


def xTaskNotifyAndQuery(xTaskToNotify: Any, ulValue: int, eAction: int,
                        pulPreviousNotifyValue: Any) -> int:
    k = _k()
    k.sched_point()
    r = _notify(k, xTaskToNotify, ulValue, eAction, pulPreviousNotifyValue)
    k._maybe_yield()
    return r


def xTaskNotifyFromISR(xTaskToNotify: Any, ulValue: int, eAction: int,
                       pxHigherPriorityTaskWoken: Any = None) -> int:
    k = _k()
    return _from_isr(k, pxHigherPriorityTaskWoken,
                     lambda: _notify(k, xTaskToNotify, ulValue, eAction))


def xTaskNotifyAndQueryFromISR(xTaskToNotify: Any, ulValue: int, eAction: int,
                               pulPreviousNotifyValue: Any,
                               pxHigherPriorityTaskWoken: Any = None) -> int:
    k = _k()
    return _from_isr(k, pxHigherPriorityTaskWoken,
                     lambda: _notify(k, xTaskToNotify, ulValue, eAction, pulPreviousNotifyValue))


def _notify_block(k: Any, t: Any, ticks: int, reason: str) -> None:
    if ticks == 0:
        return
    t.notify_state = _WAITING
    k.block(reason, ("notify", t), ticks)


def ulTaskNotifyTake(xClearCountOnExit: int, xTicksToWait: int) -> int:
    """Wait for the notification value to be non-zero; clear it or decrement it on exit."""
    k = _k()
    k.sched_point()
    t = k.current_task
    if t is None:
        k._misuse("ulTaskNotifyTake outside a task")
    if t.notify_value == 0:
        _notify_block(k, t, xTicksToWait, "notify_take")
    v = t.notify_value
    if v:
        t.notify_value = 0 if xClearCountOnExit else v - 1
        if k._mon:
            for hook in k._h.sync:
                hook(k.now_ns, t, ("notify", t), False)
    if k._mon:
        k._api_event("notify_take", t, bool(v), v)
    t.notify_state = _NOT_WAITING
    return v


def xTaskNotifyWait(ulBitsToClearOnEntry: int, ulBitsToClearOnExit: int,
                    pulNotificationValue: Any, xTicksToWait: int) -> int:
    k = _k()
    k.sched_point()
    t = k.current_task
    if t is None:
        k._misuse("xTaskNotifyWait outside a task")
    if t.notify_state != _RECEIVED:
        t.notify_value &= ~ulBitsToClearOnEntry & 0xFFFFFFFF
        _notify_block(k, t, xTicksToWait, "notify_wait")
    _set_out(pulNotificationValue, t.notify_value)
    got = t.notify_state == _RECEIVED
    if got:
        t.notify_value &= ~ulBitsToClearOnExit & 0xFFFFFFFF
        if k._mon:
            for hook in k._h.sync:
                hook(k.now_ns, t, ("notify", t), False)
    if k._mon:
        k._api_event("notify_wait", t, got, t.notify_value)
    t.notify_state = _NOT_WAITING
    return pdTRUE if got else pdFALSE


def xTaskNotifyStateClear(xTask: Any) -> int:
    k = _k()
    t = xTask if xTask is not None else k.current_task
    was = t.notify_state == _RECEIVED
    t.notify_state = _NOT_WAITING
    return pdTRUE if was else pdFALSE


def ulTaskNotifyValueClear(xTask: Any, ulBitsToClear: int) -> int:
    k = _k()
    t = xTask if xTask is not None else k.current_task
    v = t.notify_value
    t.notify_value &= ~ulBitsToClear & 0xFFFFFFFF
    return v


# ---------------------------------------------------------------------- indexed notifications
# Index 0 is the notification of the functions above (the TCB fields); the others live in
# the task's ``extra["notify_array"]``. configTASK_NOTIFICATION_ARRAY_ENTRIES is 1 in ESP-IDF's
# default sdkconfig (Kernel(freertos_config=...) raises it, up to 32).

def _index(k: Any, i: int, what: str) -> int:
    n = k.config["configTASK_NOTIFICATION_ARRAY_ENTRIES"]
    if not 0 <= i < n:
        k._misuse(f"{what}: index {i} out of range (configASSERT: index < "
                  f"configTASK_NOTIFICATION_ARRAY_ENTRIES = {n})")
    return i


def _slot(k: Any, t: Any, i: int) -> list:
    arr = t.extra.get("notify_array")
    if arr is None:
        n = k.config["configTASK_NOTIFICATION_ARRAY_ENTRIES"]
        arr = t.extra["notify_array"] = [[0, _NOT_WAITING] for _ in range(n)]
    return arr[i]


def _notify_at(k: Any, t: Any, i: int, value: int, action: int, prev_ref: Any = None) -> int:
    """xTaskGenericNotify at index ``i`` (> 0)."""
    if t is None:
        k._misuse("xTaskNotifyIndexed: NULL task handle")
    if t.state == "deleted":
        k._misuse(f"xTaskNotifyIndexed to deleted task '{t.name}'")
    slot = _slot(k, t, i)
    _set_out(prev_ref, slot[0])
    prev_state = slot[1]
    slot[1] = _RECEIVED
    result = pdPASS
    if action == eSetBits:
        slot[0] = (slot[0] | value) & 0xFFFFFFFF
    elif action == eIncrement:
        slot[0] = (slot[0] + 1) & 0xFFFFFFFF
    elif action == eSetValueWithOverwrite:
        slot[0] = value & 0xFFFFFFFF
    elif action == eSetValueWithoutOverwrite:
        if prev_state != _RECEIVED:
            slot[0] = value & 0xFFFFFFFF
        else:
            result = pdFAIL
    elif action != eNoAction:
        k._misuse(f"xTaskNotifyIndexed: unknown eNotifyAction {action}")
    obj = ("notify", t, i)
    if k._mon:
        k._api_event("notify", t, bool(result), slot[0])
        for hook in k._h.sync:
            hook(k.now_ns, k.actor, obj, True)
    if prev_state == _WAITING and t.state == "blocked":
        k.wake(t, True, obj)
    return result


def _gen_notify(what: str, t: Any, i: int, value: int, action: int, prev: Any,
                woken: Any, isr: bool) -> int:
    k = _k()
    _index(k, i, what)
    if isr:
        if i == 0:
            return _from_isr(k, woken, lambda: _notify(k, t, value, action, prev))
        return _from_isr(k, woken, lambda: _notify_at(k, t, i, value, action, prev))
    k.sched_point()
    r = _notify(k, t, value, action, prev) if i == 0 else _notify_at(k, t, i, value, action,
                                                                       prev)
    k._maybe_yield()
    return r


def xTaskNotifyIndexed(xTaskToNotify: Any, uxIndexToNotify: int, ulValue: int,
                       eAction: int) -> int:
    return _gen_notify("xTaskNotifyIndexed", xTaskToNotify, uxIndexToNotify, ulValue, eAction,
                       None, None, False)


def xTaskNotifyAndQueryIndexed(xTaskToNotify: Any, uxIndexToNotify: int, ulValue: int,
                               eAction: int, pulPreviousNotifyValue: Any) -> int:
    return _gen_notify("xTaskNotifyAndQueryIndexed", xTaskToNotify, uxIndexToNotify, ulValue,
                       eAction, pulPreviousNotifyValue, None, False)


def xTaskNotifyGiveIndexed(xTaskToNotify: Any, uxIndexToNotify: int) -> int:
    return _gen_notify("xTaskNotifyGiveIndexed", xTaskToNotify, uxIndexToNotify, 0, eIncrement,
                       None, None, False)


def xTaskNotifyIndexedFromISR(xTaskToNotify: Any, uxIndexToNotify: int, ulValue: int,
                              eAction: int, pxHigherPriorityTaskWoken: Any = None) -> int:
    return _gen_notify("xTaskNotifyIndexedFromISR", xTaskToNotify, uxIndexToNotify, ulValue,
                       eAction, None, pxHigherPriorityTaskWoken, True)


def xTaskNotifyAndQueryIndexedFromISR(xTaskToNotify: Any, uxIndexToNotify: int, ulValue: int,
                                      eAction: int, pulPreviousNotifyValue: Any,
                                      pxHigherPriorityTaskWoken: Any = None) -> int:
    return _gen_notify("xTaskNotifyAndQueryIndexedFromISR", xTaskToNotify, uxIndexToNotify,
                       ulValue, eAction, pulPreviousNotifyValue, pxHigherPriorityTaskWoken, True)


def vTaskNotifyGiveIndexedFromISR(xTaskToNotify: Any, uxIndexToNotify: int,
                                  pxHigherPriorityTaskWoken: Any = None) -> None:
    _gen_notify("vTaskNotifyGiveIndexedFromISR", xTaskToNotify, uxIndexToNotify, 0, eIncrement,
                None, pxHigherPriorityTaskWoken, True)


def ulTaskNotifyTakeIndexed(uxIndexToWaitOn: int, xClearCountOnExit: int,
                            xTicksToWait: int) -> int:
    k = _k()
    if _index(k, uxIndexToWaitOn, "ulTaskNotifyTakeIndexed") == 0:
        return ulTaskNotifyTake(xClearCountOnExit, xTicksToWait)
    k.sched_point()
    t = k.current_task
    if t is None:
        k._misuse("ulTaskNotifyTakeIndexed outside a task")
    slot = _slot(k, t, uxIndexToWaitOn)
    obj = ("notify", t, uxIndexToWaitOn)
    if slot[0] == 0 and xTicksToWait:
        slot[1] = _WAITING
        k.block("notify_take", obj, xTicksToWait)
    v = slot[0]
    if v:
        slot[0] = 0 if xClearCountOnExit else v - 1
        if k._mon:
            for hook in k._h.sync:
                hook(k.now_ns, t, obj, False)
    if k._mon:
        k._api_event("notify_take", t, bool(v), v)
    slot[1] = _NOT_WAITING
    return v


def xTaskNotifyWaitIndexed(uxIndexToWaitOn: int, ulBitsToClearOnEntry: int,
                           ulBitsToClearOnExit: int, pulNotificationValue: Any,
                           xTicksToWait: int) -> int:
    k = _k()
    if _index(k, uxIndexToWaitOn, "xTaskNotifyWaitIndexed") == 0:
        return xTaskNotifyWait(ulBitsToClearOnEntry, ulBitsToClearOnExit, pulNotificationValue,
                               xTicksToWait)
    k.sched_point()
    t = k.current_task
    if t is None:
        k._misuse("xTaskNotifyWaitIndexed outside a task")
    slot = _slot(k, t, uxIndexToWaitOn)
    obj = ("notify", t, uxIndexToWaitOn)
    if slot[1] != _RECEIVED:
        slot[0] &= ~ulBitsToClearOnEntry & 0xFFFFFFFF
        if xTicksToWait:
            slot[1] = _WAITING
            k.block("notify_wait", obj, xTicksToWait)
    _set_out(pulNotificationValue, slot[0])
    got = slot[1] == _RECEIVED
    if got:
        slot[0] &= ~ulBitsToClearOnExit & 0xFFFFFFFF
        if k._mon:
            for hook in k._h.sync:
                hook(k.now_ns, t, obj, False)
    if k._mon:
        k._api_event("notify_wait", t, got, slot[0])
    slot[1] = _NOT_WAITING
    return pdTRUE if got else pdFALSE


def xTaskNotifyStateClearIndexed(xTask: Any, uxIndexToClear: int) -> int:
    k = _k()
    if _index(k, uxIndexToClear, "xTaskNotifyStateClearIndexed") == 0:
        return xTaskNotifyStateClear(xTask)
    t = xTask if xTask is not None else k.current_task
    slot = _slot(k, t, uxIndexToClear)
    was = slot[1] == _RECEIVED
    if was:
        slot[1] = _NOT_WAITING
    return pdTRUE if was else pdFALSE


def ulTaskNotifyValueClearIndexed(xTask: Any, uxIndexToClear: int, ulBitsToClear: int) -> int:
    k = _k()
    if _index(k, uxIndexToClear, "ulTaskNotifyValueClearIndexed") == 0:
        return ulTaskNotifyValueClear(xTask, ulBitsToClear)
    t = xTask if xTask is not None else k.current_task
    slot = _slot(k, t, uxIndexToClear)
    v = slot[0]
    slot[0] &= ~ulBitsToClear & 0xFFFFFFFF
    return v


# ---------------------------------------------------------------------- event groups

def xEventGroupCreate() -> EventGroup:
    return EventGroup(_k(), site=_site())


def xEventGroupCreateStatic(pxEventGroupBuffer: Any) -> EventGroup:
    return _static(EventGroup(_k(), site=_site()), pxEventGroupBuffer,
                   "xEventGroupCreateStatic")


def xEventGroupSetBits(xEventGroup: EventGroup, uxBitsToSet: int) -> int:
    return _obj(xEventGroup, "xEventGroupSetBits").set(uxBitsToSet)


def _set_bits_callback(g: EventGroup, bits: int) -> None:
    """vEventGroupSetBitsCallback: runs in the timer service task."""
    g.set(bits)


def _clear_bits_callback(g: EventGroup, bits: int) -> None:
    """vEventGroupClearBitsCallback: runs in the timer service task."""
    g.clear(bits)


def xEventGroupSetBitsFromISR(xEventGroup: EventGroup, uxBitsToSet: int,
                              pxHigherPriorityTaskWoken: Any = None) -> int:
    """Deferred, as in FreeRTOS: a pended call that sets the bits when "Tmr Svc" runs;
    pdFAIL if the timer command queue is full."""
    g = _obj(xEventGroup, "xEventGroupSetBitsFromISR")
    g._alive("xEventGroupSetBitsFromISR")
    return xTimerPendFunctionCallFromISR(_set_bits_callback, g, uxBitsToSet,
                                         pxHigherPriorityTaskWoken)


def xEventGroupClearBitsFromISR(xEventGroup: EventGroup, uxBitsToClear: int) -> int:
    """Deferred to "Tmr Svc" like xEventGroupSetBitsFromISR; pdFAIL if its queue is full."""
    g = _obj(xEventGroup, "xEventGroupClearBitsFromISR")
    g._alive("xEventGroupClearBitsFromISR")
    return xTimerPendFunctionCallFromISR(_clear_bits_callback, g, uxBitsToClear, None)


def xEventGroupClearBits(xEventGroup: EventGroup, uxBitsToClear: int) -> int:
    return _obj(xEventGroup, "xEventGroupClearBits").clear(uxBitsToClear)


def xEventGroupGetBits(xEventGroup: EventGroup) -> int:
    g = _obj(xEventGroup, "xEventGroupGetBits")
    g._alive("xEventGroupGetBits")
    return g.bits


xEventGroupGetBitsFromISR = xEventGroupGetBits


def xEventGroupWaitBits(xEventGroup: EventGroup, uxBitsToWaitFor: int, xClearOnExit: int,
                        xWaitForAllBits: int, xTicksToWait: int) -> int:
    return _obj(xEventGroup, "xEventGroupWaitBits").wait(
        uxBitsToWaitFor, bool(xClearOnExit), bool(xWaitForAllBits), xTicksToWait)


def xEventGroupSync(xEventGroup: EventGroup, uxBitsToSet: int, uxBitsToWaitFor: int,
                    xTicksToWait: int) -> int:
    return _obj(xEventGroup, "xEventGroupSync").sync(uxBitsToSet, uxBitsToWaitFor, xTicksToWait)


def vEventGroupDelete(xEventGroup: EventGroup) -> None:
    _obj(xEventGroup, "vEventGroupDelete").delete()


# ---------------------------------------------------------------------- critical sections

def portMUX_INITIALIZER_UNLOCKED() -> PortMux:
    """A fresh, unlocked spinlock (call it: each call gives a new lock)."""
    return PortMux(_site())


def portMUX_TYPE(name: str | None = None) -> PortMux:
    """Alias of :func:`portMUX_INITIALIZER_UNLOCKED` that reads like a declaration."""
    return PortMux(_site(), name)


def spinlock_initialize(mux: PortMux) -> None:
    mux.owner = None
    mux.count = 0


def portENTER_CRITICAL(mux: PortMux) -> None:
    k = _k()
    k.sched_point()
    k.enter_critical(mux)


def portEXIT_CRITICAL(mux: PortMux) -> None:
    _k().exit_critical(mux)


def portENTER_CRITICAL_ISR(mux: PortMux) -> None:
    _k().enter_critical(mux)


def portEXIT_CRITICAL_ISR(mux: PortMux) -> None:
    _k().exit_critical(mux)


taskENTER_CRITICAL = portENTER_CRITICAL
taskEXIT_CRITICAL = portEXIT_CRITICAL
taskENTER_CRITICAL_ISR = portENTER_CRITICAL_ISR
taskEXIT_CRITICAL_ISR = portEXIT_CRITICAL_ISR
portENTER_CRITICAL_SAFE = portENTER_CRITICAL_ISR
portEXIT_CRITICAL_SAFE = portEXIT_CRITICAL_ISR


# ---------------------------------------------------------------------- system

def esp_restart() -> None:
    """Restart the chip: every task ends and the app starts again; devices keep state."""
    _k().restart()


def esp_get_free_heap_size() -> int:
    return 256 * 1024


def cpu_us(us: float, jitter_us: int = 0) -> None:
    """Declare ``us`` µs of CPU work here (plus a jitter choice of 0..jitter_us µs)."""
    k = _k()
    extra = k.choose("jitter", jitter_us + 1, k.current_task) if jitter_us else 0
    k.cpu_ns(int(round((us + extra) * 1000)))



__all__ = [n for n in globals() if not n.startswith("_")] + [
    "portMAX_DELAY", "tskNO_AFFINITY", "configMAX_PRIORITIES", "configTICK_RATE_HZ",
    "esp_timer_create", "esp_timer_start_once", "esp_timer_start_periodic", "esp_timer_stop",
    "esp_timer_delete", "esp_timer_get_time", "esp_timer_is_active",
    "xQueueAddToSet", "xQueueCreateSet", "xQueueRemoveFromSet", "xQueueSelectFromSet",
    "xQueueSelectFromSetFromISR", "vMessageBufferDelete", "vStreamBufferDelete",
    "xMessageBufferCreate", "xMessageBufferCreateStatic", "xMessageBufferIsEmpty",
    "xMessageBufferIsFull", "xMessageBufferNextLengthBytes", "xMessageBufferReceive",
    "xMessageBufferReceiveFromISR", "xMessageBufferReset", "xMessageBufferSend",
    "xMessageBufferSendFromISR", "xMessageBufferSpacesAvailable", "xStreamBufferBytesAvailable",
    "xStreamBufferCreate", "xStreamBufferCreateStatic", "xStreamBufferIsEmpty",
    "xStreamBufferIsFull", "xStreamBufferReceive", "xStreamBufferReceiveFromISR",
    "xStreamBufferReset", "xStreamBufferSend", "xStreamBufferSendFromISR",
    "xStreamBufferSetTriggerLevel", "xStreamBufferSpacesAvailable", "pcTimerGetName",
    "pvTimerGetTimerID", "uxTimerGetReloadMode", "vTimerSetReloadMode", "vTimerSetTimerID",
    "xTimerChangePeriod", "xTimerChangePeriodFromISR", "xTimerCreate", "xTimerCreateStatic",
    "xTimerDelete", "xTimerGetExpiryTime", "xTimerGetPeriod", "xTimerGetReloadMode",
    "xTimerGetTimerDaemonTaskHandle", "xTimerIsTimerActive", "xTimerPendFunctionCall",
    "xTimerPendFunctionCallFromISR", "xTimerReset", "xTimerResetFromISR", "xTimerStart",
    "xTimerStartFromISR", "xTimerStop", "xTimerStopFromISR",
]
__all__ = sorted(set(__all__) - {"annotations", "Any", "Callable", "current_kernel", "NS_PER_TICK",
                                 "EventGroup", "PortMux", "Queue", "Semaphore"})
