"""The task and interrupt watchdogs as ESP-IDF configures them for Arduino on the ESP32-S3.

arduino-esp32 3.x (ESP-IDF 5.x) builds with ``CONFIG_ESP_TASK_WDT_TIMEOUT_S=5``,
``CONFIG_ESP_TASK_WDT_PANIC=y``, ``CONFIG_ESP_TASK_WDT_CHECK_IDLE_TASK_CPU0=y`` (CPU1's idle
task is not watched), ``CONFIG_ESP_INT_WDT_TIMEOUT_MS=300`` and ``CONFIG_ESP_INT_WDT_CHECK_CPU1=y``.

**Task watchdog (TWDT).** Its users are ``IDLE0`` (reset by the idle hook whenever core 0's idle
task runs) and every task subscribed with :func:`esp_task_wdt_add` (AsyncTCP subscribes
``async_tcp`` around each event it handles, AsyncTCP.cpp:300-310; Arduino's ``loopTask`` only
after ``enableLoopWDT()``, which this firmware never calls: firmware-tasks.md section 3). The
hardware timer restarts when every user has reset since its last restart; 5 s after that
restart the ISR prints which users did not reset and, panic being on, aborts and reboots.

**Interrupt watchdog (IWDT).** Each core's tick interrupt feeds it; interrupts off on a core
(a critical section, spinning on a mux included) for more than 300 ms starve it: a panic naming
that core, and a reboot.

Both print what the chip prints (``TWDT_LINES``, ``IWDT_LINES``), minus the lines that carry
machine addresses (``abort() was called at PC 0x...``, the register dump, ``Backtrace:``,
``ELF file SHA256:``), which an emulator has not got; the finding (kinds ``task_wdt_panic``,
``int_wdt_panic``) names the tasks instead. Then the chip restarts (``k.restart()``).

**Cost.** Nothing on the kernel's hot path: one timer event every ``CHECK_NS`` (100 ms) looks at
each core's state (the running task, when the idle task last ran, whether interrupts are off
and since when); a check also comes at the TWDT timer's expiry. An idle task's reset is known
at the check after it ran (or at once when a watchdog call finds it running), so a timer
restart that waits for it may come up to 100 ms late, and the TWDT then fires up to 100 ms after
the chip would (never before); restarts by ``esp_task_wdt_*`` calls are exact. A critical
section that is still open at a check gets one extra event at exactly 300 ms after it began, so
the IWDT fires on time.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

TWDT_TIMEOUT_NS = 5_000_000_000
IWDT_TIMEOUT_NS = 300_000_000
CHECK_NS = 100_000_000
TWDT_IDLE_CORES = (0,)
ESP_OK, ESP_ERR_INVALID_ARG, ESP_ERR_NOT_FOUND, ESP_ERR_INVALID_STATE = 0, 0x102, 0x105, 0x103

TWDT_LINES = (
    "E ({ms}) task_wdt: Task watchdog got triggered. The following tasks/users did not reset "
    "the watchdog in time:",
    "E ({ms}) task_wdt:  - {user}",  # one per user that did not reset
    "E ({ms}) task_wdt: Tasks currently running:",
    "E ({ms}) task_wdt: CPU {core}: {task}",  # one per core
    "E ({ms}) task_wdt: Aborting.",
)
IWDT_LINES = ("Guru Meditation Error: Core  {core} panic'ed (Interrupt wdt timeout on CPU{core}).",)
REBOOT_LINE = "Rebooting..."


@dataclass
class _User:
    name: str
    task: Any  # the subscribed Task (None: the idle hook of ``core``)
    core: int | None
    has_reset: bool = True  # a new user counts as reset (esp_task_wdt_add)


@dataclass
class WatchdogStats:
    """What the watchdogs did (tests and summaries)."""

    checks: int = 0
    twdt_restarts: int = 0
    panics: list[tuple[int, str, str]] = field(default_factory=list)  # (t_ns, kind, text)


class Watchdogs:
    """The TWDT and the IWDT of one emulated chip (``k.hw["watchdogs"]``)."""

    def __init__(self, k: Any, *, twdt_timeout_ns: int = TWDT_TIMEOUT_NS,
                 iwdt_timeout_ns: int = IWDT_TIMEOUT_NS, check_ns: int = CHECK_NS,
                 idle_cores: tuple[int, ...] = TWDT_IDLE_CORES) -> None:
        if check_ns <= 0 or twdt_timeout_ns <= 0 or iwdt_timeout_ns <= 0:
            raise ValueError("watchdog timeouts and the check period must be positive")
        if check_ns > iwdt_timeout_ns:
            raise ValueError(f"the check period ({check_ns} ns) must not exceed the IWDT "
                             f"timeout ({iwdt_timeout_ns} ns): a section could slip between")
        self.k = k
        self.twdt_timeout_ns = twdt_timeout_ns
        self.iwdt_timeout_ns = iwdt_timeout_ns
        self.check_ns = check_ns
        self.idle_cores = tuple(idle_cores)
        self.stats = WatchdogStats()
        self.boot = -1
        self._new_boot()
        k.call_at(k.now_ns + check_ns, self._check)

    # ---- per boot -------------------------------------------------------------------------
    def _new_boot(self) -> None:
        k = self.k
        self.boot = k.boot_count
        self.users: list[_User] = [_User(f"IDLE{c}", None, c) for c in self.idle_cores]
        self.timer_start = k.now_ns
        self.last_check = k.now_ns
        self.idle_seen = {c: k.cores[c].current.is_idle for c in self.idle_cores}
        self._exact: set[tuple[int, int]] = set()

    # ---- the task watchdog API ------------------------------------------------------------
    def add(self, task: Any) -> int:
        """esp_task_wdt_add: subscribe ``task``."""
        if task is None:
            return ESP_ERR_INVALID_ARG
        self._sync_boot()
        if any(u.task is task for u in self.users):
            return ESP_ERR_INVALID_ARG
        self.users.append(_User(task.name, task, task.affinity))
        self._maybe_restart(self.k.now_ns)  # the timer restarts if every user has reset
        return ESP_OK

    def delete(self, task: Any) -> int:
        """esp_task_wdt_delete: unsubscribe ``task``; the timer restarts if the rest reset."""
        self._sync_boot()
        for i, u in enumerate(self.users):
            if u.task is task:
                del self.users[i]
                self._maybe_restart(self.k.now_ns)
                return ESP_OK
        return ESP_ERR_NOT_FOUND

    def reset(self, task: Any) -> int:
        """esp_task_wdt_reset from ``task``."""
        self._sync_boot()
        for u in self.users:
            if u.task is task:
                u.has_reset = True
                self._maybe_restart(self.k.now_ns)
                return ESP_OK
        return ESP_ERR_NOT_FOUND

    def _sync_boot(self) -> None:
        if self.boot != self.k.boot_count:
            self._new_boot()

    def _maybe_restart(self, now: int) -> None:
        k = self.k
        for u in self.users:  # an idle task running right now runs its hook now
            if u.task is None and not u.has_reset and k.cores[u.core].current.is_idle:
                u.has_reset = True
        if all(u.has_reset for u in self.users):
            for u in self.users:
                u.has_reset = False
            self.timer_start = now
            self.stats.twdt_restarts += 1

    # ---- the periodic check ---------------------------------------------------------------
    def _check(self) -> None:
        k = self.k
        self._sync_boot()
        now = k.now_ns
        self.stats.checks += 1
        for c in self.idle_cores:
            core = k.cores[c]
            running = core.current.is_idle
            if running or self.idle_seen[c] or core.idle_since > self.last_check:
                for u in self.users:
                    if u.task is None and u.core == c:
                        u.has_reset = True  # the idle hook ran since the last check
            self.idle_seen[c] = running
        self.last_check = now
        self._maybe_restart(now)
        if now - self.timer_start >= self.twdt_timeout_ns:
            self._twdt_fire(now)
            return
        for core in k.cores:
            if core.crit:
                since = core.crit_since
                if now - since >= self.iwdt_timeout_ns:
                    self._iwdt_fire(core.id)
                    return
                key = (core.id, since)
                if key not in self._exact:
                    self._exact.add(key)
                    k.call_at(since + self.iwdt_timeout_ns, self._iwdt_exact, core.id, since,
                              self.boot)
        # the next check: the period, or the timer's expiry if that comes first
        k.call_at(min(now + self.check_ns, self.timer_start + self.twdt_timeout_ns), self._check)

    def _iwdt_exact(self, core_id: int, since: int, boot: int) -> None:
        k = self.k
        self._exact.discard((core_id, since))
        core = k.cores[core_id]
        if boot == k.boot_count and core.crit and core.crit_since == since:
            self._iwdt_fire(core_id)

    # ---- panics ---------------------------------------------------------------------------
    def _print(self, lines: list[str]) -> None:
        for line in lines:
            self.k.serial_write_line(line)

    def _twdt_fire(self, now: int) -> None:
        k = self.k
        ms = (now - k.boot_ns) // 1_000_000
        late = [u for u in self.users if not u.has_reset]
        head, user_l, running_l, cpu_l, abort_l = TWDT_LINES
        lines = [head.format(ms=ms)]
        for u in late:
            cpu = "CPU 0/1" if u.core is None else f"CPU {u.core}"
            lines.append(user_l.format(ms=ms, user=f"{u.name} ({cpu})"))
        lines.append(running_l.format(ms=ms))
        running = [k.cores[c].current.name for c in range(len(k.cores))]
        lines += [cpu_l.format(ms=ms, core=c, task=name) for c, name in enumerate(running)]
        lines.append(abort_l.format(ms=ms))
        self._panic("task_wdt_panic", lines,
                    f"task watchdog: {', '.join(u.name for u in late)} did not reset it within "
                    f"{self.twdt_timeout_ns / 1e9:g} s; running: "
                    + ", ".join(f"CPU {c}: {n}" for c, n in enumerate(running)),
                    tasks=tuple(running), core=0)

    def _iwdt_fire(self, core_id: int) -> None:
        k = self.k
        core = k.cores[core_id]
        dur = k.now_ns - core.crit_since
        who = core.current.name
        muxes = ", ".join(getattr(m, "name", "?") or "?" for m in core.crit_muxes)
        self._panic("int_wdt_panic", [IWDT_LINES[0].format(core=core_id)],
                    f"interrupt watchdog: interrupts off on CPU{core_id} for {dur / 1e6:.1f} ms "
                    f"(> {self.iwdt_timeout_ns / 1e6:g} ms) in '{who}' holding {muxes or '-'}",
                    tasks=(who,), core=core_id)

    def _panic(self, kind: str, lines: list[str], message: str, *, tasks: tuple, core: int) -> None:
        k = self.k
        self._print(lines + [REBOOT_LINE])
        self.stats.panics.append((k.now_ns, kind, "\n".join(lines)))
        k.report(kind, message, severity="error", task=tasks[0] if tasks else None, core=core,
                 tasks=tasks)
        k.call_at(k.now_ns + self.check_ns, self._check)  # the watchdogs of the next boot
        k.restart()  # from kernel context: the event loop restarts the chip after this event


def install_watchdogs(k: Any, **kw: Any) -> Watchdogs:
    """Arm the TWDT and the IWDT on ``k`` (once; before or during the run)."""
    w = k.hw.get("watchdogs")
    if w is None:
        w = k.hw["watchdogs"] = Watchdogs(k, **kw)
    return w


def _wdt() -> tuple[Any, Any]:
    from emu.kernel import current_kernel
    k = current_kernel()
    return k, k.hw.get("watchdogs")


def esp_task_wdt_add(task_handle: Any = None) -> int:
    """Subscribe a task (None: the calling one) to the task watchdog."""
    k, w = _wdt()
    if w is None:
        return ESP_ERR_INVALID_STATE
    return w.add(k.current_task if task_handle is None else task_handle)


def esp_task_wdt_delete(task_handle: Any = None) -> int:
    """Unsubscribe a task (None: the calling one)."""
    k, w = _wdt()
    if w is None:
        return ESP_ERR_INVALID_STATE
    return w.delete(k.current_task if task_handle is None else task_handle)


def esp_task_wdt_reset() -> int:
    """The calling task resets the task watchdog."""
    k, w = _wdt()
    if w is None:
        return ESP_ERR_INVALID_STATE
    return w.reset(k.current_task)


__all__ = ["IWDT_LINES", "TWDT_LINES", "Watchdogs", "esp_task_wdt_add", "esp_task_wdt_delete",
           "esp_task_wdt_reset", "install_watchdogs"]
