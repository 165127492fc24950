"""Which stretch of a run the timeline plot shows when the user names none.

The rule (deterministic, the same for the robot and for a small program): the plot is
:data:`WIDTH_NS` wide; its start is a multiple of :data:`STEP_NS`; it is the candidate with
the most *activity* (task runs started on a core, ISRs included, plus bus transactions started:
what the plot draws) among the candidates that start at or after the end of boot and end by
the end of the run; on a tie the middle one of the first stretch of consecutive best
candidates (so a lone burst sits in the middle of the plot, not at its edge). The end of boot
is the last task creation (after it every task of the program exists: the robot's ``setup()``
is done starting tasks), unless that leaves less than one plot width of run, then the run's
start. When nothing happens after boot the whole run is searched; a run shorter than the plot
is shown whole. A run whose end is no whole step leaves its last fraction of a step out.
"""

from __future__ import annotations

from typing import Any

WIDTH_NS = 20_000_000
STEP_NS = 1_000_000
_STEPS = WIDTH_NS // STEP_NS


class Activity:
    """Task runs and bus transactions per :data:`STEP_NS` bin of the run."""

    __slots__ = ("runs", "bus")

    def __init__(self) -> None:
        self.runs: dict[int, int] = {}
        self.bus: dict[int, int] = {}

    def run(self, t: int) -> None:
        """A core started running a (non-idle) task at ``t``."""
        k = t // STEP_NS
        self.runs[k] = self.runs.get(k, 0) + 1

    def transaction(self, t: int) -> None:
        """A bus transaction started at ``t``."""
        k = t // STEP_NS
        self.bus[k] = self.bus.get(k, 0) + 1

    def count(self, k: int) -> tuple[int, int]:
        """(task runs, bus transactions) in the plot window starting at bin ``k``."""
        return (sum(self.runs.get(j, 0) for j in range(k, k + _STEPS)),
                sum(self.bus.get(j, 0) for j in range(k, k + _STEPS)))


def ms(ns: int) -> str:
    """A time in ms for titles: 4560, 539.28."""
    return f"{ns / 1e6:g}"


def given(start_ns: int, end_ns: int) -> dict[str, Any]:
    """The plot window a user named."""
    return {"start_ns": start_ns, "end_ns": end_ns, "rule": "given", "reason": "as given"}


def _busiest(act: Activity, lo: int, end: int) -> tuple[int, tuple[int, int]]:
    """The candidate start bin from ``lo`` (ns) with the most activity, and its counts.

    Of equally busy starts, the middle of the first stretch of them. The score of a start only
    changes where an active bin enters or leaves its window, so this walks those points (the
    work follows the trace's activity, not its length: a damaged time cannot make it huge)."""
    first = -(-lo // STEP_NS)
    last = max((end - WIDTH_NS) // STEP_NS, 0)
    if first > last:  # the run's last plot width starts before the first full step
        first = last
    hi = last + _STEPS - 1  # the last bin a candidate window covers
    delta: dict[int, int] = {}
    for table in (act.runs, act.bus):
        for j, w in table.items():
            if w and first <= j <= hi:
                s = max(j - _STEPS + 1, first)  # the first start whose window holds bin j
                delta[s] = delta.get(s, 0) + w
                if j + 1 <= last:  # the first start past it
                    delta[j + 1] = delta.get(j + 1, 0) - w
    points = sorted(set(delta) | {first})
    best, best_start, best_len = -1, first, 1
    score, run_start, run_score = 0, first, None
    for n, p in enumerate(points):
        score += delta.get(p, 0)
        if score != run_score:
            run_start, run_score = p, score
        stop = points[n + 1] if n + 1 < len(points) else last + 1
        if score > best:
            best, best_start = score, run_start
        if run_start == best_start and score == best:
            best_len = stop - run_start  # the first best stretch, as far as it goes
    k = best_start + (best_len - 1) // 2
    return k, act.count(k)


def choose(act: Activity, start_ns: int, end_ns: int, last_create_ns: int | None
           ) -> dict[str, Any]:
    """The plot window for a run from ``start_ns`` to ``end_ns`` (see the module docstring):
    start_ns, end_ns, rule (whole_run, after_boot, busiest, first), reason, and the counts."""
    if end_ns - start_ns <= WIDTH_NS:
        stop = end_ns if end_ns > start_ns else start_ns + WIDTH_NS  # an empty trace
        return {"start_ns": start_ns, "end_ns": stop, "rule": "whole_run",
                "reason": "the whole run"}
    boot = last_create_ns if last_create_ns is not None else start_ns
    if boot > end_ns - WIDTH_NS:
        boot = start_ns
    k, (runs, bus) = _busiest(act, max(boot, start_ns), end_ns)
    rule = "after_boot" if boot > start_ns else "busiest"
    if runs + bus == 0 and boot > start_ns:
        k, (runs, bus) = _busiest(act, start_ns, end_ns)
        rule = "busiest"
    what = f"{runs} task run{'s' * (runs != 1)}, {bus} bus transaction{'s' * (bus != 1)}"
    width = f"{ms(WIDTH_NS)} ms"
    if runs + bus == 0:
        return {"start_ns": start_ns, "end_ns": start_ns + WIDTH_NS, "rule": "first",
                "reason": f"nothing runs in this trace: its first {width}"}
    if rule == "after_boot":
        reason = (f"the busiest {width} after boot (the last task was created at "
                  f"{ms(boot)} ms): {what}")
    else:
        reason = f"the busiest {width} of the run: {what}"
    a = k * STEP_NS
    return {"start_ns": a, "end_ns": a + WIDTH_NS, "rule": rule, "reason": reason,
            "boot_end_ns": boot, "task_runs": runs, "bus_transactions": bus}


def label(window: dict[str, Any]) -> str:
    """Which window: "window 4560-4580 ms"."""
    return f"window {ms(window['start_ns'])}-{ms(window['end_ns'])} ms"


def title(window: dict[str, Any]) -> str:
    """Which window and why: "window 4560-4580 ms: <reason>"."""
    return f"{label(window)}: {window['reason']}"
