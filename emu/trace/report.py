"""The timing report: a text table for the terminal, JSON for programs, PNG plots.

Plots (matplotlib, Agg backend): ``timeline.png`` (per core the running task, per task its
state, per bus its transactions, for a window of the run: the one asked for, else the one
:mod:`emu.trace.window` picks, named with the reason in the title), ``jitter.png`` (a histogram
per task with periods) and ``lock_waits.png`` (a histogram per contended lock).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from typing import Any

from emu.trace import format as F
from emu.trace import window as W
from emu.trace.analysis import Analysis, analyze
from emu.trace.reader import Trace
from emu.trace.states import BLOCKED, READY, RUNNING, Sched

DEFAULT_TIMELINE_NS = W.WIDTH_NS
_UNITS = ((1_000_000_000, "s"), (1_000_000, "ms"), (1_000, "µs"), (1, "ns"))


def fmt_ns(ns: float | None) -> str:
    """A duration for people: 150 µs, 1.25 ms, 0 (exact values are in the JSON)."""
    if ns is None:
        return "-"
    if ns == 0:
        return "0"
    for scale, unit in _UNITS:
        if abs(ns) >= scale:
            return f"{ns / scale:.3f}".rstrip("0").rstrip(".") + f" {unit}"
    return f"{ns:.3g} ns"


def _d(dist: dict[str, Any] | None, key: str) -> str:
    return fmt_ns(dist[key]) if dist else "-"


def _three(dist: dict[str, Any] | None) -> str:
    return "/".join(_d(dist, k) for k in ("p50", "p99", "max")) if dist else "-"


def _pct(v: float | None) -> str:
    return "-" if v is None else f"{v:.2f}%"


def _blocked(v: dict[str, Any] | None) -> str:
    if not v:
        return "-"
    on = v["reason"] or "?"
    if v.get("object"):
        on += f" {v['object']}"
    return f"{fmt_ns(v['ns'])} ({on})"


def _who(v: dict[str, Any] | None) -> str:
    return "-" if not v else f"{fmt_ns(v['ns'])} ({v['task']})"


Column = tuple[str, Callable[[dict[str, Any]], Any]]

#: the report's tables: (title, data key, columns)
TABLES: tuple[tuple[str, str, tuple[Column, ...]], ...] = (
    ("Cores", "cores", (
        ("core", lambda r: r["core"]),
        ("load", lambda r: _pct(r["load_pct"])),
        ("busy", lambda r: fmt_ns(r["busy_ns"])),
        ("window", lambda r: fmt_ns(r["window_ns"])),
        ("window load min", lambda r: _pct(r["window_load_pct"]["min"])),
        ("max", lambda r: _pct(r["window_load_pct"]["max"])),
        ("at", lambda r: fmt_ns(r["window_load_pct"]["max_at_ns"])),
    )),
    ("Tasks", "tasks", (
        ("task", lambda r: r["name"]),
        ("prio", lambda r: r["prio"]),
        ("cpu", lambda r: _pct(r["cpu_pct"])),
        ("jobs", lambda r: r["activations"]),
        ("period p50", lambda r: _d(r["period"], "p50")),
        ("jitter p50/p99/max", lambda r: _three(r["jitter"])),
        ("response p50/p99/max", lambda r: _three(r["response"])),
        ("exec max", lambda r: _d(r["execution"], "max")),
        ("misses", lambda r: r["deadline_misses"]),
        ("longest blocked (on)", lambda r: _blocked(r["longest_wait"] or r["longest_blocked"])),
    )),
    ("Locks", "locks", (
        ("lock", lambda r: r["name"]),
        ("kind", lambda r: r["kind"]),
        ("takes", lambda r: r["takes"]),
        ("contended", lambda r: r["contended"]),
        ("timeouts", lambda r: r["timeouts"]),
        ("wait p50/p99/max", lambda r: _three(r["wait"])),
        ("hold p50/p99/max", lambda r: _three(r["hold"])),
        ("longest hold (by)", lambda r: _who(r["longest_hold"])),
    )),
    ("Queues", "queues", (
        ("queue", lambda r: r["name"]),
        ("sends", lambda r: r["sends"]),
        ("full", lambda r: r["send_fails"]),
        ("receives", lambda r: r["receives"]),
        ("empty", lambda r: r["receive_fails"]),
        ("max depth", lambda r: r["max_depth"]),
    )),
    ("Buses", "buses", (
        ("bus", lambda r: r["name"]),
        ("transactions", lambda r: r["transactions"]),
        ("bytes", lambda r: r["bytes"]),
        ("utilization", lambda r: _pct(r["utilization_pct"])),
        ("errors", lambda r: r["errors"]),
        ("longest", lambda r: "-" if not r["longest"] else
         f"{fmt_ns(r['longest']['dur_ns'])} ({r['longest']['rw']} {r['longest']['addr']} "
         f"{r['longest']['nbytes']}B)"),
    )),
    ("Interrupts off", "critical_sections.interrupts_off", (
        ("core", lambda r: r["core"]),
        ("sections", lambda r: r["sections"]),
        ("total", lambda r: fmt_ns(r["total_ns"])),
        ("longest", lambda r: _who(r["longest"])),
        ("mux", lambda r: r["longest"]["mux"] if r["longest"] else "-"),
    )),
    ("Interrupt handlers", "isrs", (
        ("core", lambda r: r["core"]),
        ("isr", lambda r: r["name"]),
        ("count", lambda r: r["count"]),
    )),
    ("Markers (ranges)", "ranges", (
        ("range", lambda r: r["name"]),
        ("count", lambda r: r.get("n", 0)),
        ("p50/p99/max", lambda r: _three(r if "n" in r else None)),
    )),
    ("Findings", "findings", (
        ("kind", lambda r: r["kind"]),
        ("at", lambda r: fmt_ns(r["t_ns"])),
        ("task", lambda r: r["task"] or "-"),
        ("message", lambda r: r["message"][:100]),
    )),
)


def _get(data: dict[str, Any], path: str) -> Any:
    for part in path.split("."):
        data = data.get(part) if isinstance(data, dict) else None
    return data


def table(rows: Sequence[dict[str, Any]], cols: Sequence[Column]) -> str:
    """An aligned text table."""
    cells = [[h for h, _ in cols]] + [[str(f(r)) for _, f in cols] for r in rows]
    widths = [max(len(c[i]) for c in cells) for i in range(len(cols))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)).rstrip()
             for row in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def text_report(analysis: Analysis) -> str:
    """The whole report as text."""
    d = analysis.data
    run = d["run"]
    seed = run["meta"].get("seed", "?")
    out = [f"Timing report: {fmt_ns(run['duration_ns'])} of virtual time, {run['events']} "
           f"events, seed {seed}, {run['boots']} boot(s)"]
    for title, key, cols in TABLES:
        rows = _get(d, key)
        if rows:
            out += ["", title, table(rows, cols)]
    crit = d["critical_sections"]["longest"]
    if crit:
        out += ["", f"Longest critical section: {fmt_ns(crit['ns'])} on {crit['mux']} by "
                    f"{crit['task']} at {fmt_ns(crit['at_ns'])}"]
    if "window" in d:
        w = d["window"]
        loads = ", ".join(f"core {c['core']} {_pct(c['load_pct'])}" for c in w["cores"])
        out += ["", f"Window {fmt_ns(w['start_ns'])} .. {fmt_ns(w['end_ns'])}: {loads}"]
    pw = d.get("plot_window")
    if pw:
        out += ["", f"Timeline plot: {W.title(pw)}"]
    return "\n".join(out) + "\n"


def json_report(analysis: Analysis) -> str:
    """The report as JSON (the analysis data)."""
    return analysis.to_json()


# ---------------------------------------------------------------------------- plots

class _Collect(Sched):
    """Running and ready/blocked intervals within a window, for the timeline plot."""

    def __init__(self, trace: Trace, lo: int, hi: int) -> None:
        super().__init__(trace)
        self.lo, self.hi = lo, hi
        self.cores: dict[int, list[tuple[int, int, int]]] = {}
        self.tasks: dict[int, list[tuple[int, int, int]]] = {}
        self.buses: dict[str, list[tuple[int, int, int]]] = {}
        self.c_since: dict[int, tuple[int, int]] = {}
        self.t_since: dict[int, tuple[int, int]] = {}

    def _add(self, out: list[tuple[int, int, int]], a: int, b: int, v: int,
             tick: bool = False) -> None:
        """Keep the span [a, b) clipped to the window; ``tick``: keep it even if it lasted
        no time (a run: Python code takes no virtual time)."""
        a, b = max(a, self.lo), min(b, self.hi)
        if b > a or (b == a and tick and self.lo <= a < self.hi):
            out.append((a, b, v))

    def core_changed(self, t: int, core: int, old: int, new: int) -> None:
        prev = self.c_since.pop(core, None)
        if prev is not None:
            self._add(self.cores.setdefault(core, []), prev[0], t, prev[1], True)
        self.cores.setdefault(core, [])
        if new >= 0 and not self.idle[new]:
            self.c_since[core] = (t, new)

    def changed(self, t: int, task: int, old: int, new: int) -> None:
        info = self.trace.tasks[task]
        if info.is_idle or info.is_isr:
            return
        prev = self.t_since.pop(task, None)
        if prev is not None:
            self._add(self.tasks.setdefault(task, []), prev[0], t, prev[1],
                      prev[1] == RUNNING)
        self.tasks.setdefault(task, [])
        if new in (RUNNING, READY, BLOCKED):
            self.t_since[task] = (t, new)

    def collect(self) -> _Collect:
        for ev in self.trace.events():
            if ev[1] > self.hi:
                break
            self.feed(ev)
            if ev[0] == F.EVENT and ev[3] == "i2c":
                f = ev[4]
                start = f.get("start_ns", ev[1])
                dur = f.get("dur_ns", 0)
                if isinstance(start, int) and isinstance(dur, int):
                    self._add(self.buses.setdefault(str(f.get("bus", "i2c")), []), start,
                              start + dur, 0)
        end = min(self.hi, max(self.trace.end_ns, self.lo))
        for core, (a, v) in self.c_since.items():
            self._add(self.cores[core], a, end, v, True)
        for task, (a, v) in self.t_since.items():
            self._add(self.tasks[task], a, end, v, v == RUNNING)
        return self


def _plt() -> Any:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _save(fig: Any, path: str) -> str:
    fig.savefig(path, dpi=110, metadata={"Software": None})
    _plt().close(fig)
    return path


def plot_window(trace: Trace, window: tuple[int, int] | dict[str, Any] | None
                ) -> dict[str, Any]:
    """The plot window as :func:`emu.trace.window.choose` gives it: ``window`` (start, end) ns
    as given, a chosen one as is, or (None) the one the analysis of ``trace`` picks."""
    if window is None:
        return analyze(trace).data["plot_window"]
    if isinstance(window, dict):
        return window
    return W.given(*window)


def plot_timeline(trace: Trace, path: str,
                  window: tuple[int, int] | dict[str, Any] | None = None) -> str:
    """Per core the running task, per task its state and per bus its transactions, over
    ``window``: (start, end) ns, an analysis' ``plot_window``, or None for the one
    :mod:`emu.trace.window` picks (the title names the window and why)."""
    plt = _plt()
    pw = plot_window(trace, window)
    lo, hi = pw["start_ns"], pw["end_ns"]
    c = _Collect(trace, lo, hi).collect()
    tasks = sorted(t for t, spans in c.tasks.items() if spans)
    cmap = plt.get_cmap("tab10")
    color = {t: cmap(i % 10) for i, t in enumerate(tasks)}
    rows = [f"core {k}" for k in sorted(c.cores)] + [trace.task_label(t) for t in tasks] + \
        [f"{b} busy" for b in c.buses]
    fig, ax = plt.subplots(figsize=(11, 0.45 * len(rows) + 1.4))
    y = len(rows) - 1
    def bar(a: int, b: int, yy: float, h: float, col: Any) -> None:
        if b > a:
            ax.broken_barh([((a - lo) / 1e6, (b - a) / 1e6)], (yy - h / 2, h), facecolors=col)
        else:  # ran for no virtual time: a tick
            ax.vlines((a - lo) / 1e6, yy - h / 2, yy + h / 2, colors=[col], linewidth=1.2)

    for core in sorted(c.cores):
        for a, b, task in c.cores[core]:
            bar(a, b, y, 0.8, color.get(task, "grey"))
        y -= 1
    for task in tasks:
        for a, b, st in c.tasks[task]:
            if st == RUNNING:
                bar(a, b, y, 0.8, color[task])
            elif st == READY:
                bar(a, b, y, 0.3, "#d0d0d0")
            else:
                bar(a, b, y, 0.06, "#909090")
        y -= 1
    for bus in c.buses:
        for a, b, _ in c.buses[bus]:
            bar(a, b, y, 0.5, "#6a5acd")
        y -= 1
    ax.set_yticks(range(len(rows)))
    ax.set_yticklabels(list(reversed(rows)))
    ax.set_xlim(0, (hi - lo) / 1e6)
    ax.set_xlabel(f"time (ms) from {lo / 1e6:g} ms  —  bars and ticks: running; light: ready; "
                  "line: blocked")
    ax.set_title(f"Per-core timeline, {W.label(pw)}\n{pw['reason']}", fontsize=10)
    ax.grid(axis="x", alpha=0.3)
    fig.tight_layout()
    return _save(fig, path)


def _hist_grid(series: dict[str, list[int]], title: str, xlabel: str, path: str) -> str | None:
    items = [(k, v) for k, v in series.items() if len(v) >= 2][:12]
    if not items:
        return None
    plt = _plt()
    n = len(items)
    cols = min(3, n)
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 2.8 * rows), squeeze=False)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    for ax, (name, values) in zip(axes.flat, items, strict=False):
        ax.hist([v / 1e3 for v in values], bins=min(40, max(5, len(set(values)))),
                color="#4c72b0")
        ax.set_title(name, fontsize=9)
        ax.set_xlabel(xlabel, fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path)


def plot_jitter(analysis: Analysis, path: str) -> str | None:
    """Histograms of each task's activation jitter (tasks with at least two periods)."""
    return _hist_grid(analysis.samples["jitter"], "Activation jitter |period - nominal|",
                      "jitter (µs)", path)


def plot_lock_waits(analysis: Analysis, path: str) -> str | None:
    """Histograms of each contended lock's wait times."""
    return _hist_grid(analysis.samples["lock_wait"], "Lock wait times", "wait (µs)", path)


def write_pngs(trace: Trace, analysis: Analysis, out_dir: str | os.PathLike,
               window: tuple[int, int] | None = None) -> list[str]:
    """Write timeline.png, jitter.png and lock_waits.png (those with data) into ``out_dir``;
    the timeline shows ``window`` (ns) if given, else the analysis' ``plot_window``."""
    out_dir = os.fspath(out_dir)
    os.makedirs(out_dir, exist_ok=True)
    pw = W.given(*window) if window is not None else analysis.data.get("plot_window")
    paths = [plot_timeline(trace, os.path.join(out_dir, "timeline.png"), pw),
             plot_jitter(analysis, os.path.join(out_dir, "jitter.png")),
             plot_lock_waits(analysis, os.path.join(out_dir, "lock_waits.png"))]
    return [p for p in paths if p]
