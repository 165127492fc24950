"""Timing detectors: the task and interrupt watchdogs, and deadline overruns of periodic tasks."""

from __future__ import annotations

from typing import Any

from emu.detectors.base import Detector, port_site

__all__ = ["Deadlines", "InterruptWatchdog", "TaskWatchdog"]


class TaskWatchdog(Detector):
    """ESP-IDF's task watchdog: a core's idle task must run at least every ``timeout_ms``.

    Arduino-ESP32 watches core 0's idle task only (``cores=(0,)``); a task that never blocks
    on core 0 starves it. Reported as "task_wdt" at the virtual time the watchdog would fire,
    naming the task running on the starved core.
    """

    name = "task_wdt"
    kinds = ("task_wdt",)

    def __init__(self, timeout_ms: float = 5000.0, cores: tuple[int, ...] = (0,)) -> None:
        super().__init__()
        self.timeout_ms = timeout_ms
        self.timeout_ns = int(timeout_ms * 1e6)
        self.cores = tuple(cores)

    def options(self) -> dict[str, Any]:
        return {"timeout_ms": self.timeout_ms, "cores": list(self.cores)}

    def reset(self) -> None:
        k = self.k
        self.fed = {c: k.now_ns for c in self.cores}  # last time the idle task was left
        self.idle = {c: k.cores[c].current.is_idle for c in self.cores}
        self.fired: set[int] = set()
        for c in self.cores:
            k.call_at(k.now_ns + self.timeout_ns, self._check, c)

    def switch(self, t_ns: int, core: int, prev: Any, nxt: Any) -> None:
        if core in self.idle:
            if nxt.is_idle:
                self.idle[core] = True
            elif prev.is_idle:
                self.idle[core] = False
                self.fed[core] = t_ns

    def _check(self, core: int) -> None:
        k = self.k
        now = k.now_ns
        if self.idle[core]:
            due = now + self.timeout_ns
        else:
            due = self.fed[core] + self.timeout_ns
            if due <= now and core not in self.fired:
                self.fired.add(core)
                hog = k.cores[core].current
                self.emit("task_wdt", f"Task watchdog got triggered: IDLE{core} (CPU {core}) did "
                          f"not run for {(now - self.fed[core]) / 1e6:.1f} ms; '{hog.name}' "
                          f"(priority {hog.prio}) is running on core {core}", severity="error",
                          tasks=(hog.name,), task=hog.name, core=core)
                return
        if k.has_pending_events or any(c.runnable for c in k.cores):  # only while the run goes on
            k.call_at(max(due, now + 1), self._check, core)


class InterruptWatchdog(Detector):
    """ESP-IDF's interrupt watchdog: interrupts off (a critical section) for over ``timeout_ms``.

    Checked when the outermost critical section of a core ends (its length counts the spin
    waiting for the mux) and at the end of the run for one still open. Kind "int_wdt".
    """

    name = "int_wdt"
    kinds = ("int_wdt",)

    def __init__(self, timeout_ms: float = 300.0) -> None:
        super().__init__()
        self.timeout_ms = timeout_ms
        self.timeout_ns = int(timeout_ms * 1e6)

    def options(self) -> dict[str, Any]:
        return {"timeout_ms": self.timeout_ms}

    def crit(self, t_ns: int, core: int, mux: Any, enter: bool, spin_ns: int) -> None:
        if not enter:
            c = self.k.cores[core]
            if c.crit == 0 and t_ns - c.crit_since > self.timeout_ns:
                self._check(core, t_ns - c.crit_since, c.current, port_site(2), "ending")

    def _check(self, core: int, dur: int, who: Any, site: str, where: str) -> None:
        if dur <= self.timeout_ns:
            return
        self.emit("int_wdt", f"Interrupt watchdog timeout on CPU{core}: interrupts were off for "
                  f"{dur / 1e6:.1f} ms (> {self.timeout_ms} ms) in a critical section {where} "
                  f"at {site} in '{who.name}'", severity="error", tasks=(who.name,),
                  sites=(site,), task=who.name, core=core)

    def on_end(self, kernel: Any) -> None:
        for c in kernel.cores:
            if c.crit:
                self._check(c.id, kernel.now_ns - c.crit_since, c.current, "?", "still open")


class Deadlines(Detector):
    """Deadline overruns of periodic tasks.

    ``xTaskDelayUntil`` returning pdFALSE (the period already passed) is "deadline_overrun";
    ``periods`` ({task name: period ms}) also checks the gap between a task's activations (when
    it first runs after a delay) against its period plus ``slack_ms``, which catches periodic
    tasks written with ``vTaskDelay``.

    Only overruns the chip could show count: the holds an exploration injected into the task
    itself during the period (``Task.hold_ns``; no interrupt or stall on the chip stops a
    running high-priority task for that long) are taken off its lateness first. Holds of other
    tasks stay in: they stand for the ordering changes the schedule explores.
    """

    name = "deadline"
    kinds = ("deadline_overrun",)

    def __init__(self, periods: dict[str, float] | None = None, slack_ms: float = 1.0) -> None:
        super().__init__()
        self.periods = dict(periods or {})
        self.slack_ms = slack_ms
        self._limit = {n: int((p + slack_ms) * 1e6) for n, p in self.periods.items()}

    def options(self) -> dict[str, Any]:
        return {"periods": self.periods, "slack_ms": self.slack_ms}

    def reset(self) -> None:
        self.last: dict[int, int] = {}
        self.pending: set[int] = set()
        self.reported: set[str] = set()
        # task id -> its hold_ns at its last activation / at its last xTaskDelayUntil wait
        self.hold_act: dict[int, int] = {}
        self.hold_wait: dict[int, int] = {}

    @staticmethod
    def _held_since(task: Any, marks: dict[int, int]) -> int:
        """Exploration hold the task got since its mark in ``marks``; moves the mark."""
        held = task.hold_ns - marks.get(task.id, 0)
        marks[task.id] = task.hold_ns
        return held

    def event(self, t_ns: int, actor: Any, kind: str, fields: dict[str, Any]) -> None:
        if kind != "overrun":
            return
        if actor is not None and not actor.is_isr:
            k = self.k
            wake_ns = k.boot_ns + fields.get("wake", 0) * 1_000_000
            late = t_ns - wake_ns
            # holds since it last waited (on time): an overrun does not wait, so lateness
            # and holds both accumulate until it does
            if actor.hold_ns - self.hold_wait.get(actor.id, 0) >= late:
                return  # the holds made it late, not the firmware
        name = fields.get("task") or (actor.name if actor is not None else "?")
        site = port_site(2)
        self.emit("deadline_overrun", f"deadline overrun: xTaskDelayUntil in '{name}' at "
                  f"{site} returned pdFALSE (wake tick {fields.get('wake')} already passed at "
                  f"tick {fields.get('tick')})", severity="error", tasks=(name,),
                  sites=(site,))

    def task_state(self, t_ns: int, task: Any, state: str, reason: str | None, obj: Any) -> None:
        if state == "blocked" and reason == "delay_until":
            self.hold_wait[task.id] = task.hold_ns
        if state == "blocked" and reason in ("delay", "delay_until") and task.name in self._limit:
            self.pending.add(task.id)

    def switch(self, t_ns: int, core: int, prev: Any, nxt: Any) -> None:
        if nxt.id not in self.pending:
            return
        self.pending.discard(nxt.id)
        last = self.last.get(nxt.id)
        self.last[nxt.id] = t_ns
        held = self._held_since(nxt, self.hold_act)
        if last is None or nxt.name in self.reported:
            return
        gap = t_ns - last
        if gap - held > self._limit[nxt.name]:
            self.reported.add(nxt.name)
            self.emit("deadline_overrun", f"deadline overrun: '{nxt.name}' activated "
                      f"{gap / 1e6:.3f} ms after its previous activation (period "
                      f"{self.periods[nxt.name]} ms + slack {self.slack_ms} ms)",
                      severity="error", tasks=(nxt.name,), task=nxt.name, core=core, gap_ns=gap)
