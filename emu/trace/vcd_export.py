"""VCD export (pyvcd) for GTKWave: a wire per task (running), per core (busy, interrupts off,
ISR events), per bus (busy) and a variable per device signal (``signal``, ``pwm`` and
``motor`` events: see :func:`~emu.trace.timeline.signals_of`).

VCD declares every variable before the first change, so a first pass over the records finds the
buses and signals (and each signal's type); the second streams the timeline's items.
"""

from __future__ import annotations

import os
import re
from typing import Any

from vcd import VCDWriter

from emu.trace import format as F
from emu.trace.reader import Trace
from emu.trace.timeline import BEGIN, COUNTER, END, INSTANT, TRACK, Timeline, signals_of

_BAD = re.compile(r"[^A-Za-z0-9_]")


def _ident(name: str, used: set[str]) -> str:
    """A VCD-safe, unique variable name."""
    base = _BAD.sub("_", name).strip("_") or "v"
    if base[0].isdigit():
        base = "_" + base
    n, k = base, 1
    while n in used:
        k += 1
        n = f"{base}_{k}"
    used.add(n)
    return n


def _discover(trace: Trace) -> tuple[list[str], dict[str, str]]:
    """Bus names and signal names with their VCD type, in order of first appearance."""
    buses: dict[str, None] = {}
    sigs: dict[str, str] = {}
    for ev in trace.events():
        if ev[0] != F.EVENT:
            continue
        kind, f = ev[3], ev[4]
        if kind == "i2c":
            buses.setdefault(str(f.get("bus", "i2c")), None)
        else:
            for name, v in signals_of(kind, f):
                typ = "wire" if isinstance(v, bool) or v in (0, 1) else (
                    "integer" if isinstance(v, int) else "real")
                old = sigs.get(name)
                if old is None or old == "wire" or (old == "integer" and typ == "real"):
                    sigs[name] = typ
    return list(buses), sigs


def export_vcd(trace: Trace, path: str | os.PathLike) -> str:
    """Write ``trace`` as a VCD file (1 ns timescale) to ``path``; returns the path."""
    path = os.fspath(path)
    buses, sigs = _discover(trace)
    used: set[str] = set()
    with open(path, "w", encoding="ascii", errors="replace") as f, \
            VCDWriter(f, timescale="1 ns", date="virtual time",
                      version="bugbot-emu trace export") as w:
        tasks: dict[int, Any] = {}
        for i, info in enumerate(trace.tasks):
            if not (info.is_idle or info.is_isr):
                tasks[i] = w.register_var("bugbot.tasks", _ident(trace.task_labels[i], used),
                                          "wire", size=1, init=0)
        ncores = max([t.affinity + 1 for t in trace.tasks if t.is_idle] + [2])
        busy, irq_off, isr, run = {}, {}, {}, {}
        for c in range(ncores):
            busy[c] = w.register_var("bugbot.cores", f"core{c}_busy", "wire", size=1, init=0)
            run[c] = w.register_var("bugbot.cores", f"core{c}_task", "integer", size=16, init=0)
            irq_off[c] = w.register_var("bugbot.cores", f"core{c}_irq_off", "wire", size=1,
                                        init=0)
            isr[c] = w.register_var("bugbot.cores", f"core{c}_isr", "event", size=1)
        bus_vars = {b: w.register_var("bugbot.buses", _ident(f"{b}_busy", used), "wire",
                                      size=1, init=0) for b in buses}
        sig_vars = {}
        for name, typ in sigs.items():
            size = 1 if typ == "wire" else 64
            init: Any = 0.0 if typ == "real" else 0
            sig_vars[name] = (w.register_var("bugbot.signals", _ident(name, used), typ,
                                             size=size, init=init), typ)
        label_id = {lab: i + 1 for i, lab in enumerate(trace.task_labels)}
        keys: dict[int, tuple] = {}
        depth: dict[int, int] = {}
        lanes_open: dict[str, int] = {}
        for item in Timeline(trace).items():
            kind = item[0]
            if kind == TRACK:
                keys[item[1]] = item[5]
                continue
            key = keys[item[2]]
            t = item[1]
            what = key[0]
            if what == "task" and key[1] in tasks:
                if kind == BEGIN:
                    w.change(tasks[key[1]], t, 1 if item[3] == "Running" else 0)
                elif kind == END:
                    w.change(tasks[key[1]], t, 0)
            elif what == "core":
                if kind == BEGIN:
                    w.change(busy[key[1]], t, 1)
                    w.change(run[key[1]], t, label_id.get(item[3], 0))
                elif kind == END:
                    w.change(busy[key[1]], t, 0)
                    w.change(run[key[1]], t, 0)
            elif what == "crit" and kind in (BEGIN, END):
                d = depth.get(item[2], 0) + (1 if kind == BEGIN else -1)
                depth[item[2]] = d
                w.change(irq_off[key[1]], t, 1 if d > 0 else 0)
            elif what == "isr" and kind == INSTANT:
                w.change(isr[key[1]], t, True)
            elif what == "bus" and kind in (BEGIN, END) and key[1] in bus_vars:
                n = lanes_open.get(key[1], 0) + (1 if kind == BEGIN else -1)
                lanes_open[key[1]] = n
                w.change(bus_vars[key[1]], t, 1 if n > 0 else 0)
            elif what == "signal" and kind == COUNTER and key[1] in sig_vars:
                var, typ = sig_vars[key[1]]
                v = item[3]
                w.change(var, t, float(v) if typ == "real" else int(v))
    return path
