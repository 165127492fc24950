"""FreeRTOS software timers (the timer service task and its command queue) and ESP-IDF
``esp_timer``.

As in FreeRTOS, "Tmr Svc" (configTIMER_TASK_PRIORITY 1, no affinity, ESP-IDF's defaults) is
created when the scheduler starts. Every ``xTimerStart``/``Stop``/``Reset``/``ChangePeriod``/
``Delete`` (and ``xTimerPendFunctionCall``) is a command sent to its queue "TmrQ" (length
configTIMER_QUEUE_LENGTH, with the caller's block time; a full queue makes the call fail);
commands take effect when "Tmr Svc" runs at its priority, a start counting the period from the
tick of the call. Timers expire on tick boundaries; an auto-reload timer that fell behind runs
its callback once per missed period (FreeRTOS 10.5's prvReloadTimer). ``esp_timer`` callbacks
run in the "esp_timer" task (priority 22, core 0) at µs resolution; periodic timers keep their
phase (next = previous expiry + period); that task is created on first use.
"""

from __future__ import annotations

import bisect
from collections.abc import Callable
from typing import Any

from emu.kernel import Kernel, current_kernel, portMAX_DELAY

TIMER_TASK_PRIORITY = 1  # ESP-IDF's CONFIG_FREERTOS_TIMER_TASK_PRIORITY (Kernel.config)
TIMER_TASK_STACK = 2048
ESP_TIMER_TASK_PRIORITY = 22
ESP_TIMER_TASK_STACK = 3584

# the timer command ids of FreeRTOS's timers.c
tmrCOMMAND_EXECUTE_CALLBACK_FROM_ISR = -2
tmrCOMMAND_EXECUTE_CALLBACK = -1
tmrCOMMAND_START_DONT_TRACE = 0
tmrCOMMAND_START = 1
tmrCOMMAND_RESET = 2
tmrCOMMAND_STOP = 3
tmrCOMMAND_CHANGE_PERIOD = 4
tmrCOMMAND_DELETE = 5
tmrFIRST_FROM_ISR_COMMAND = 6
tmrCOMMAND_START_FROM_ISR = 6
tmrCOMMAND_RESET_FROM_ISR = 7
tmrCOMMAND_STOP_FROM_ISR = 8
tmrCOMMAND_CHANGE_PERIOD_FROM_ISR = 9

_STARTS = (tmrCOMMAND_START, tmrCOMMAND_RESET, tmrCOMMAND_START_FROM_ISR,
           tmrCOMMAND_RESET_FROM_ISR, tmrCOMMAND_START_DONT_TRACE)
_STOPS = (tmrCOMMAND_STOP, tmrCOMMAND_STOP_FROM_ISR)
_PERIODS = (tmrCOMMAND_CHANGE_PERIOD, tmrCOMMAND_CHANGE_PERIOD_FROM_ISR)


def _edge(k: Kernel, timer: Any, release: bool) -> None:
    """A happens-before edge end on ``timer`` (arming releases, the callback acquires)."""
    if k._mon:
        for hook in k._h.sync:
            hook(k.now_ns, k.actor, timer, release)


class Timer:
    """A FreeRTOS software timer (``active`` is its tmrSTATUS_IS_ACTIVE bit, which only the
    timer service task changes)."""

    kind = "timer"

    def __init__(self, name: str, period: int, auto_reload: bool, timer_id: Any,
                 callback: Callable, static: bool = False) -> None:
        self.name = name
        self.period = period
        self.auto_reload = auto_reload
        self.timer_id = timer_id
        self.callback = callback
        self.active = False
        self.expiry = 0
        self.seq = 0
        self.in_list = False
        self.static = static
        self.deleted = False
        self.lock_class: str | None = None

    def describe(self) -> str:
        return f"timer '{self.name}'"

    def __repr__(self) -> str:
        return f"<Timer {self.name!r} period={self.period}>"


class TimerService:
    """The timer service task, its command queue and its list of active timers."""

    def __init__(self, k: Kernel) -> None:
        from emu.rtos_objects import Queue
        self.k = k
        cfg = k.config
        self.queue = Queue(k, cfg["configTIMER_QUEUE_LENGTH"], 0, name="TmrQ", site="freertos")
        self.active: list[tuple[int, int, Timer]] = []  # (expiry, insertion seq, timer)
        self._seq = 0
        self.task = k.create_task(self._run, "Tmr Svc", cfg["configTIMER_TASK_STACK_DEPTH"],
                                  None, cfg["configTIMER_TASK_PRIORITY"], None,
                                  site="freertos", system=True, waits_on=self.queue)

    @staticmethod
    def get(k: Kernel) -> TimerService:
        svc = k.sys.get("timer_service")
        if svc is None:
            svc = k.sys["timer_service"] = TimerService(k)
        return svc

    # ------------------------------------------------------------ commands (caller side)

    def command(self, cmd: int, t: Any, value: Any, ticks: int, woken: Any = None,
                extra: Any = None) -> int:
        """xTimerGenericCommand: send ``cmd`` to TmrQ; pdPASS or pdFAIL (the queue stayed
        full). From a task with the scheduler running it waits up to ``ticks``; otherwise
        (scheduler suspended, or a FromISR command) it does not wait."""
        from emu.freertos import _from_isr
        k = self.k
        q = self.queue
        msg = (cmd, t, value, extra)
        if cmd >= tmrFIRST_FROM_ISR_COMMAND or cmd == tmrCOMMAND_EXECUTE_CALLBACK_FROM_ISR:
            return _from_isr(k, woken, lambda: q.send(msg, 0, from_isr=True))
        if isinstance(t, Timer):
            _edge(k, t, True)  # the command happens-before what the service does with it
        me = k._cur
        if me is None or k._isr_core is not None or k.cores[me.core].sched_suspended:
            ticks = 0
        return 1 if q.send(msg, ticks) else 0

    # ------------------------------------------------------------ the service task

    def _insert(self, t: Timer, expiry: int, now: int, cmd_time: int) -> bool:
        """prvInsertTimerInActiveList: True if the expiry already passed (process it now)."""
        t.expiry = expiry
        if expiry <= now and now - cmd_time >= t.period:
            return True
        self._seq += 1
        t.seq = self._seq
        bisect.insort(self.active, (expiry, t.seq, t), key=lambda e: (e[0], e[1]))
        t.in_list = True
        return False

    def _remove(self, t: Timer) -> None:
        if t.in_list:
            t.in_list = False
            for i, e in enumerate(self.active):
                if e[2] is t:
                    del self.active[i]
                    break

    def _fire(self, t: Timer) -> None:
        k = self.k
        if k._mon:
            k._api_event("timer_fire", t, True, None)
        _edge(k, t, False)
        t.callback(t)

    def _reload(self, t: Timer, expired: int, now: int) -> None:
        """prvReloadTimer: re-insert for the next period; each period already missed runs the
        callback once more."""
        while self._insert(t, expired + t.period, now, expired):
            expired += t.period
            self._fire(t)

    def _run(self, _arg: Any) -> None:
        k = self.k
        q = self.queue
        while True:
            # prvGetNextExpireTime / prvProcessTimerOrBlockTask
            now = k.tick_now()
            if self.active and self.active[0][0] <= now:
                expiry, _, t = self.active.pop(0)
                t.in_list = False
                if t.auto_reload:
                    self._reload(t, expiry, now)
                else:
                    t.active = False
                self._fire(t)
            elif not q.items:  # vQueueWaitForMessageRestricted
                wait = portMAX_DELAY if not self.active else self.active[0][0] - now
                q.receivers.add(k._cur)
                k.block("receive", q, wait)
            self._process_commands()

    def _process_commands(self) -> None:
        """prvProcessReceivedCommands: every command in the queue, in order."""
        k = self.k
        q = self.queue
        while True:
            ok, msg = q.receive(0)
            if not ok:
                return
            cmd, t, value, extra = msg
            if cmd < 0:  # xTimerPendFunctionCall(FromISR)
                t(value, extra)
                continue
            self._remove(t)
            now = k.tick_now()
            if cmd in _STARTS:
                t.active = True
                if self._insert(t, value + t.period, now, value):
                    if t.auto_reload:
                        self._reload(t, value + t.period, now)
                    else:
                        t.active = False
                    self._fire(t)
            elif cmd in _STOPS:
                t.active = False
            elif cmd in _PERIODS:
                t.active = True
                t.period = value
                self._insert(t, now + value, now, now)
            elif cmd == tmrCOMMAND_DELETE:
                t.active = False
                t.deleted = True  # freed (dynamic) or handed back (static)


def _check(t: Timer, what: str) -> Timer:
    if t is None:
        current_kernel()._misuse(f"{what}: NULL timer handle")
    if t.deleted:
        current_kernel()._misuse(f"{what}: use of deleted timer '{t.name}'")
    return t


def _svc() -> TimerService:
    return TimerService.get(current_kernel())


def xTimerCreate(pcTimerName: str, xTimerPeriodInTicks: int, uxAutoReload: int,
                 pvTimerID: Any, pxCallbackFunction: Callable) -> Timer:
    """Create a (dormant) software timer."""
    k = current_kernel()
    if xTimerPeriodInTicks <= 0:
        k._misuse(f"xTimerCreate '{pcTimerName}' with period {xTimerPeriodInTicks}")
    if not callable(pxCallbackFunction):
        k._misuse(f"xTimerCreate '{pcTimerName}': callback is not callable")
    TimerService.get(k)
    return Timer(pcTimerName, int(xTimerPeriodInTicks), bool(uxAutoReload), pvTimerID,
                 pxCallbackFunction)


def xTimerCreateStatic(pcTimerName: str, xTimerPeriodInTicks: int, uxAutoReload: int,
                       pvTimerID: Any, pxCallbackFunction: Callable,
                       pxTimerBuffer: Any) -> Timer:
    """Create a timer in caller-provided memory (``pxTimerBuffer`` must not be NULL)."""
    if pxTimerBuffer is None:
        current_kernel()._misuse(f"xTimerCreateStatic '{pcTimerName}': NULL pxTimerBuffer")
    t = xTimerCreate(pcTimerName, xTimerPeriodInTicks, uxAutoReload, pvTimerID,
                     pxCallbackFunction)
    t.static = True
    return t


def _tick() -> int:
    return current_kernel().tick_now()


def xTimerStart(xTimer: Timer, xTicksToWait: int = 0) -> int:
    """Send a start command (the period counts from now); pdFAIL if TmrQ stayed full."""
    t = _check(xTimer, "xTimerStart")
    return _svc().command(tmrCOMMAND_START, t, _tick(), xTicksToWait)


def xTimerReset(xTimer: Timer, xTicksToWait: int = 0) -> int:
    t = _check(xTimer, "xTimerReset")
    return _svc().command(tmrCOMMAND_RESET, t, _tick(), xTicksToWait)


def xTimerStop(xTimer: Timer, xTicksToWait: int = 0) -> int:
    t = _check(xTimer, "xTimerStop")
    return _svc().command(tmrCOMMAND_STOP, t, 0, xTicksToWait)


def xTimerChangePeriod(xTimer: Timer, xNewPeriod: int, xTicksToWait: int = 0) -> int:
    """Change the period; the service (re)starts the timer from when it processes this."""
    t = _check(xTimer, "xTimerChangePeriod")
    if xNewPeriod <= 0:
        current_kernel()._misuse(f"xTimerChangePeriod '{t.name}' to {xNewPeriod}")
    return _svc().command(tmrCOMMAND_CHANGE_PERIOD, t, int(xNewPeriod), xTicksToWait)


def xTimerDelete(xTimer: Timer, xTicksToWait: int = 0) -> int:
    t = _check(xTimer, "xTimerDelete")
    return _svc().command(tmrCOMMAND_DELETE, t, 0, xTicksToWait)


def xTimerStartFromISR(xTimer: Timer, pxHigherPriorityTaskWoken: Any = None) -> int:
    t = _check(xTimer, "xTimerStartFromISR")
    return _svc().command(tmrCOMMAND_START_FROM_ISR, t, _tick(), 0, pxHigherPriorityTaskWoken)


def xTimerResetFromISR(xTimer: Timer, pxHigherPriorityTaskWoken: Any = None) -> int:
    t = _check(xTimer, "xTimerResetFromISR")
    return _svc().command(tmrCOMMAND_RESET_FROM_ISR, t, _tick(), 0, pxHigherPriorityTaskWoken)


def xTimerStopFromISR(xTimer: Timer, pxHigherPriorityTaskWoken: Any = None) -> int:
    t = _check(xTimer, "xTimerStopFromISR")
    return _svc().command(tmrCOMMAND_STOP_FROM_ISR, t, 0, 0, pxHigherPriorityTaskWoken)


def xTimerChangePeriodFromISR(xTimer: Timer, xNewPeriod: int,
                              pxHigherPriorityTaskWoken: Any = None) -> int:
    t = _check(xTimer, "xTimerChangePeriodFromISR")
    if xNewPeriod <= 0:
        current_kernel()._misuse(f"xTimerChangePeriodFromISR '{t.name}' to {xNewPeriod}")
    return _svc().command(tmrCOMMAND_CHANGE_PERIOD_FROM_ISR, t, int(xNewPeriod), 0,
                          pxHigherPriorityTaskWoken)


def xTimerPendFunctionCall(xFunctionToPend: Callable, pvParameter1: Any, ulParameter2: int,
                           xTicksToWait: int) -> int:
    """Run ``xFunctionToPend(pvParameter1, ulParameter2)`` in the timer service task."""
    return _svc().command(tmrCOMMAND_EXECUTE_CALLBACK, xFunctionToPend, pvParameter1,
                          xTicksToWait, extra=ulParameter2)


def xTimerPendFunctionCallFromISR(xFunctionToPend: Callable, pvParameter1: Any,
                                  ulParameter2: int, pxHigherPriorityTaskWoken: Any = None) -> int:
    return _svc().command(tmrCOMMAND_EXECUTE_CALLBACK_FROM_ISR, xFunctionToPend, pvParameter1,
                          0, pxHigherPriorityTaskWoken, extra=ulParameter2)


def xTimerIsTimerActive(xTimer: Timer) -> int:
    """pdTRUE once the service has processed a start (not when the command is only queued)."""
    return 1 if _check(xTimer, "xTimerIsTimerActive").active else 0


def pvTimerGetTimerID(xTimer: Timer) -> Any:
    return _check(xTimer, "pvTimerGetTimerID").timer_id


def vTimerSetTimerID(xTimer: Timer, pvNewID: Any) -> None:
    _check(xTimer, "vTimerSetTimerID").timer_id = pvNewID


def pcTimerGetName(xTimer: Timer) -> str:
    return _check(xTimer, "pcTimerGetName").name


def vTimerSetReloadMode(xTimer: Timer, xAutoReload: int) -> None:
    """Set auto-reload (pdTRUE) or one-shot at once (not a command)."""
    _check(xTimer, "vTimerSetReloadMode").auto_reload = bool(xAutoReload)


def uxTimerGetReloadMode(xTimer: Timer) -> int:
    return 1 if _check(xTimer, "uxTimerGetReloadMode").auto_reload else 0


xTimerGetReloadMode = uxTimerGetReloadMode


def xTimerGetPeriod(xTimer: Timer) -> int:
    return _check(xTimer, "xTimerGetPeriod").period


def xTimerGetExpiryTime(xTimer: Timer) -> int:
    """The tick (TickType_t) at which the timer expires next."""
    return _check(xTimer, "xTimerGetExpiryTime").expiry & 0xFFFFFFFF


def xTimerGetTimerDaemonTaskHandle() -> Any:
    return _svc().task


# ---------------------------------------------------------------------- esp_timer

class EspTimer:
    """An esp_timer: a one-shot or periodic µs timer whose callback runs in the esp_timer task."""

    def __init__(self, callback: Callable, arg: Any, name: str) -> None:
        self.callback = callback
        self.arg = arg
        self.name = name
        self.period_us = 0
        self.next_ns = 0
        self.handle: Any = None
        self.deleted = False

    @property
    def active(self) -> bool:
        return self.handle is not None and self.handle.pending


class EspTimerService:
    """The esp_timer task: runs expired callbacks in order."""

    def __init__(self, k: Kernel) -> None:
        self.k = k
        self.pending: list[EspTimer] = []
        self.task = k.create_task(self._run, "esp_timer", ESP_TIMER_TASK_STACK, None,
                                  ESP_TIMER_TASK_PRIORITY, 0, site="esp-idf")

    @staticmethod
    def get(k: Kernel) -> EspTimerService:
        svc = k.sys.get("esp_timer")
        if svc is None:
            svc = k.sys["esp_timer"] = EspTimerService(k)
        return svc

    def schedule(self, t: EspTimer) -> None:
        _edge(self.k, t, True)
        t.handle = self.k.call_at(t.next_ns, self._expire, t, waker=True)

    def _expire(self, t: EspTimer) -> None:
        from emu.freertos import _notify, eIncrement
        if t.period_us:
            t.next_ns += t.period_us * 1000
            self.schedule(t)
        else:
            t.handle = None
        self.pending.append(t)
        _notify(self.k, self.task, 0, eIncrement)

    def _run(self, _arg: Any) -> None:
        from emu.freertos import ulTaskNotifyTake
        while True:
            ulTaskNotifyTake(1, portMAX_DELAY)
            while self.pending:
                t = self.pending.pop(0)
                if not t.deleted:
                    _edge(self.k, t, False)
                    t.callback(t.arg)


def esp_timer_create(create_args: dict, out_handle: Any = None) -> Any:
    """esp_timer_create({"callback": fn, "arg": x, "name": "n"}, [handle]) -> ESP_OK."""
    k = current_kernel()
    if not callable(create_args.get("callback")):
        k._misuse("esp_timer_create: create_args['callback'] is not callable")
    EspTimerService.get(k)
    t = EspTimer(create_args["callback"], create_args.get("arg"), create_args.get("name", "timer"))
    if isinstance(out_handle, list):
        out_handle[0] = t
        return 0
    return t if out_handle is None else 0


def _esp_check(t: EspTimer, what: str) -> EspTimer:
    if t is None or t.deleted:
        current_kernel()._misuse(f"{what}: invalid or deleted esp_timer")
    return t


def esp_timer_start_once(timer: EspTimer, timeout_us: int) -> int:
    k = current_kernel()
    t = _esp_check(timer, "esp_timer_start_once")
    if t.active:
        return 0x103  # ESP_ERR_INVALID_STATE
    t.period_us = 0
    t.next_ns = k.now_ns + int(timeout_us) * 1000
    EspTimerService.get(k).schedule(t)
    return 0


def esp_timer_start_periodic(timer: EspTimer, period_us: int) -> int:
    k = current_kernel()
    t = _esp_check(timer, "esp_timer_start_periodic")
    if t.active:
        return 0x103
    t.period_us = int(period_us)
    t.next_ns = k.now_ns + t.period_us * 1000
    EspTimerService.get(k).schedule(t)
    return 0


def esp_timer_stop(timer: EspTimer) -> int:
    t = _esp_check(timer, "esp_timer_stop")
    if not t.active:
        return 0x103
    t.handle.cancel()
    t.handle = None
    return 0


def esp_timer_delete(timer: EspTimer) -> int:
    t = _esp_check(timer, "esp_timer_delete")
    if t.active:
        return 0x103
    t.deleted = True
    return 0


def esp_timer_is_active(timer: EspTimer) -> bool:
    return _esp_check(timer, "esp_timer_is_active").active


def esp_timer_get_time() -> int:
    """Microseconds since boot."""
    return current_kernel().uptime_ns // 1000

