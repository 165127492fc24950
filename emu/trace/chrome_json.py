"""Chrome trace-event JSON export (chrome://tracing, Perfetto's legacy importer, speedscope).

A process per timeline group and a thread per track; slices are ``B``/``E`` pairs that nest
properly per thread, point events ``i``, counters ``C``, flows ``s``/``f``. Timestamps are in
microseconds (virtual time, three decimals: exact to the nanosecond). Written one event per
line as it streams out of the timeline.
"""

from __future__ import annotations

import json
import os
from typing import IO, Any

from emu.trace.reader import Trace
from emu.trace.timeline import BEGIN, COUNTER, END, GROUP_RANK, GROUPS, INSTANT, TRACK, Timeline

_dumps = json.JSONEncoder(ensure_ascii=False, separators=(",", ":")).encode


def _us(t: int) -> float | int:
    """ns -> µs, as an int when whole (shorter files, same value)."""
    return t // 1000 if t % 1000 == 0 else t / 1000


class _Out:
    def __init__(self, f: IO[str]) -> None:
        self.f = f
        self.first = True

    def put(self, ev: dict[str, Any]) -> None:
        self.f.write(("\n" if self.first else ",\n") + _dumps(ev))
        self.first = False


def export_chrome_json(trace: Trace, path: str | os.PathLike, *,
                       load_bin_ns: int = 1_000_000) -> str:
    """Write ``trace`` as Chrome trace-event JSON to ``path``; returns the path."""
    path = os.fspath(path)
    groups = dict(GROUPS)
    where: dict[int, tuple[int, int, str]] = {}  # track -> (pid, tid, name)
    named: set[int] = set()
    with open(path, "w", encoding="utf-8") as f:
        f.write('{"displayTimeUnit":"ns","otherData":')
        f.write(_dumps({"format": "bugbot-emu trace", "meta": trace.meta}))
        f.write(',"traceEvents":[')
        out = _Out(f)
        for item in Timeline(trace, load_bin_ns).items():
            kind = item[0]
            if kind == TRACK:
                _, track, group, name, _tkind, _key, rank = item
                pid = GROUP_RANK[group] + 1
                where[track] = (pid, track + 1, name)
                if pid not in named:
                    named.add(pid)
                    out.put({"ph": "M", "name": "process_name", "pid": pid,
                             "args": {"name": groups[group]}})
                    out.put({"ph": "M", "name": "process_sort_index", "pid": pid,
                             "args": {"sort_index": pid}})
                out.put({"ph": "M", "name": "thread_name", "pid": pid, "tid": track + 1,
                         "args": {"name": name}})
                out.put({"ph": "M", "name": "thread_sort_index", "pid": pid, "tid": track + 1,
                         "args": {"sort_index": rank}})
                continue
            pid, tid, tname = where[item[2]]
            ts = _us(item[1])
            if kind == BEGIN:
                ev: dict[str, Any] = {"ph": "B", "ts": ts, "pid": pid, "tid": tid,
                                      "name": item[3]}
                if item[4]:
                    ev["args"] = item[4]
                out.put(ev)
                for fid in item[5]:
                    out.put({"ph": "f", "bp": "e", "id": fid, "ts": ts, "pid": pid, "tid": tid,
                             "name": "wake", "cat": "flow"})
            elif kind == END:
                out.put({"ph": "E", "ts": ts, "pid": pid, "tid": tid})
            elif kind == INSTANT:
                ev = {"ph": "i", "s": "t", "ts": ts, "pid": pid, "tid": tid, "name": item[3]}
                if item[4]:
                    ev["args"] = item[4]
                out.put(ev)
                for fid in item[5]:
                    out.put({"ph": "s", "id": fid, "ts": ts, "pid": pid, "tid": tid,
                             "name": "wake", "cat": "flow"})
            elif kind == COUNTER:
                out.put({"ph": "C", "ts": ts, "pid": pid, "tid": tid, "name": tname,
                         "args": {"value": item[3]}})
        f.write("\n]}\n")
    return path
