"""FreeRTOS software timers (the timer service task) and ESP-IDF ``esp_timer``.

Software timers expire on tick boundaries and their callbacks run in "Tmr Svc" (priority 1,
no affinity). Timer commands take effect when called rather than through the command queue.
``esp_timer`` callbacks run in the "esp_timer" task (priority 22, core 0) at µs resolution;
periodic timers keep their phase (next = previous expiry + period). Both service tasks are
created on first use.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from emu.kernel import Kernel, current_kernel, portMAX_DELAY

TIMER_TASK_PRIORITY = 1
TIMER_TASK_STACK = 2048
ESP_TIMER_TASK_PRIORITY = 22
ESP_TIMER_TASK_STACK = 3584


def _edge(k: Kernel, timer: Any, release: bool) -> None:
    """A happens-before edge end on ``timer`` (arming releases, the callback acquires)."""
    if k._mon:
        for hook in k._h.sync:
            hook(k.now_ns, k.actor, timer, release)


class Timer:
    """A FreeRTOS software timer."""

    def __init__(self, name: str, period: int, auto_reload: bool, timer_id: Any,
                 callback: Callable) -> None:
        self.name = name
        self.period = period
        self.auto_reload = auto_reload
        self.timer_id = timer_id
        self.callback = callback
        self.active = False
        self.expiry = 0
        self.seq = 0
        self.deleted = False

    def __repr__(self) -> str:
        return f"<Timer {self.name!r} period={self.period}>"


class TimerService:
    """The timer service task and its list of active timers."""

    def __init__(self, k: Kernel) -> None:
        self.k = k
        self.timers: list[Timer] = []
        self._seq = 0
        self.task = k.create_task(self._run, "Tmr Svc", TIMER_TASK_STACK, None,
                                  TIMER_TASK_PRIORITY, None, site="freertos")

    @staticmethod
    def get(k: Kernel) -> TimerService:
        svc = k.sys.get("timer_service")
        if svc is None:
            svc = k.sys["timer_service"] = TimerService(k)
        return svc

    def arm(self, t: Timer, start_tick: int) -> None:
        _edge(self.k, t, True)  # starting a timer happens-before its callback
        self._seq += 1
        t.seq = self._seq
        t.expiry = start_tick + t.period
        t.active = True
        if t not in self.timers:
            self.timers.append(t)
        self._kick()

    def disarm(self, t: Timer) -> None:
        t.active = False
        if t in self.timers:
            self.timers.remove(t)
        self._kick()

    def _kick(self) -> None:
        from emu.freertos import _notify, eIncrement
        _notify(self.k, self.task, 0, eIncrement)

    def _run(self, _arg: Any) -> None:
        from emu.freertos import ulTaskNotifyTake
        k = self.k
        while True:
            now = k.tick_count
            due = sorted((t for t in self.timers if t.active and t.expiry <= now),
                         key=lambda t: (t.expiry, t.seq))
            for t in due:
                if t.auto_reload:
                    t.expiry += t.period
                    while t.expiry <= now:
                        t.expiry += t.period
                else:
                    self.disarm(t)
                if k._mon:
                    k._api_event("timer_fire", t, True, None)
                _edge(k, t, False)
                t.callback(t)
            active = [t.expiry for t in self.timers if t.active]
            wait = (min(active) - k.tick_count) if active else portMAX_DELAY
            ulTaskNotifyTake(1, max(wait, 0))


def _check(t: Timer, what: str) -> Timer:
    if t is None:
        current_kernel()._misuse(f"{what}: NULL timer handle")
    if t.deleted:
        current_kernel()._misuse(f"{what}: use of deleted timer '{t.name}'")
    return t


def xTimerCreate(pcTimerName: str, xTimerPeriodInTicks: int, uxAutoReload: int,
                 pvTimerID: Any, pxCallbackFunction: Callable) -> Timer:
    """Create a (dormant) software timer."""
    k = current_kernel()
    if xTimerPeriodInTicks <= 0:
        k._misuse(f"xTimerCreate '{pcTimerName}' with period {xTimerPeriodInTicks}")
    TimerService.get(k)
    return Timer(pcTimerName, int(xTimerPeriodInTicks), bool(uxAutoReload), pvTimerID,
                 pxCallbackFunction)


def xTimerStart(xTimer: Timer, xTicksToWait: int = 0) -> int:
    k = current_kernel()
    k.sched_point()
    TimerService.get(k).arm(_check(xTimer, "xTimerStart"), k.tick_count)
    k._maybe_yield()
    return 1


def xTimerReset(xTimer: Timer, xTicksToWait: int = 0) -> int:
    return xTimerStart(xTimer, xTicksToWait)


def xTimerStop(xTimer: Timer, xTicksToWait: int = 0) -> int:
    k = current_kernel()
    k.sched_point()
    TimerService.get(k).disarm(_check(xTimer, "xTimerStop"))
    return 1


def xTimerChangePeriod(xTimer: Timer, xNewPeriod: int, xTicksToWait: int = 0) -> int:
    """Change the period and (re)start the timer from now, as FreeRTOS does."""
    k = current_kernel()
    t = _check(xTimer, "xTimerChangePeriod")
    if xNewPeriod <= 0:
        k._misuse(f"xTimerChangePeriod '{t.name}' to {xNewPeriod}")
    t.period = int(xNewPeriod)
    return xTimerStart(t, xTicksToWait)


def xTimerDelete(xTimer: Timer, xTicksToWait: int = 0) -> int:
    k = current_kernel()
    t = _check(xTimer, "xTimerDelete")
    TimerService.get(k).disarm(t)
    t.deleted = True
    return 1


def xTimerIsTimerActive(xTimer: Timer) -> int:
    return 1 if _check(xTimer, "xTimerIsTimerActive").active else 0


def pvTimerGetTimerID(xTimer: Timer) -> Any:
    return _check(xTimer, "pvTimerGetTimerID").timer_id


def pcTimerGetName(xTimer: Timer) -> str:
    return _check(xTimer, "pcTimerGetName").name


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

