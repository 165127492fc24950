"""The Chrome trace-event JSON validates: phases, µs timestamps, balanced B/E per track."""

from __future__ import annotations

import json
from collections import defaultdict

import pytest

from emu.trace import export_chrome_json

PHASES = {"B", "E", "i", "C", "M", "s", "f"}


@pytest.fixture(scope="module")
def doc(small_trace, tmp_path_factory):
    path = tmp_path_factory.mktemp("cj") / "small.json"
    export_chrome_json(small_trace[1], path)
    return json.loads(path.read_text(encoding="utf-8"))


def threads(doc):
    return {(e["pid"], e["tid"]): e["args"]["name"] for e in doc["traceEvents"]
            if e["ph"] == "M" and e["name"] == "thread_name"}


def test_phases_and_timestamps(doc):
    assert doc["displayTimeUnit"] == "ns"
    assert doc["otherData"]["meta"]["seed"] == 0
    last = 0.0
    for e in doc["traceEvents"]:
        assert e["ph"] in PHASES, e
        if e["ph"] == "M":
            continue
        assert isinstance(e["ts"], (int, float)) and e["ts"] >= last
        last = e["ts"]
        assert isinstance(e["pid"], int) and isinstance(e["tid"], int)
    assert last == 20_000  # µs: the run's 20 ms


def test_balanced_begin_end_per_track(doc):
    stacks = defaultdict(list)
    slices = defaultdict(list)
    for e in doc["traceEvents"]:
        key = (e.get("pid"), e.get("tid"))
        if e["ph"] == "B":
            stacks[key].append(e)
        elif e["ph"] == "E":
            assert stacks[key], f"E without B on {key}"
            b = stacks[key].pop()
            assert e["ts"] >= b["ts"]
            slices[key].append((b["ts"], e["ts"] - b["ts"], b["name"]))
    assert not any(stacks.values())
    names = {v: k for k, v in threads(doc).items()}
    core1 = sorted(slices[names["Core 1"]])
    assert core1[:3] == [(0, 300, "ctl"), (2000, 300, "ctl"), (4000, 300, "ctl")]
    bus = sorted(slices[names["i2c0"]])
    assert bus[0] == (300, 100, "W 0x29 3B") and len(bus) == 10


def test_counters_and_flows(doc):
    names = {v: k for k, v in threads(doc).items()}
    depth = [e["args"]["value"] for e in doc["traceEvents"]
             if e["ph"] == "C" and (e["pid"], e["tid"]) == names["q depth"]]
    assert depth[:4] == [1, 0, 1, 0]
    starts = {e["id"] for e in doc["traceEvents"] if e["ph"] == "s"}
    ends = [e for e in doc["traceEvents"] if e["ph"] == "f"]
    assert ends and all(e["bp"] == "e" and e["id"] in starts for e in ends)


def test_deterministic(small_trace, tmp_path):
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    export_chrome_json(small_trace[1], a)
    export_chrome_json(small_trace[1], b)
    assert a.read_bytes() == b.read_bytes()
