"""Analysis of programs with designed timing against values worked out by hand
(see the docstrings in tests/trace/programs.py)."""

from __future__ import annotations

import json

import pytest

from emu.trace import analyze, record
from emu.trace.stats import dist, percentile

MS = 1_000_000
US = 1_000


def test_nearest_rank_percentiles():
    v = [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]
    assert percentile(v, 50) == 5 and percentile(v, 99) == 10 and percentile(v, 10) == 1
    assert dist([]) is None
    assert dist([3, 1, 2]) == {"n": 3, "min": 1, "p50": 2, "p99": 3, "max": 3, "mean": 2.0,
                               "total": 6}


def test_periodic_task_with_interference(periodic_trace):
    a = analyze(periodic_trace)
    per = a.task("per")
    assert per["periodic"] and per["activations"] == 8 and per["jobs"] == 8
    starts = [0, 5, 14.5, 15.5, 24.5, 25.5, 34.5, 35.5]
    # periods 5 9.5 1 9 1 9 1 ms
    periods = [round((b - x) * MS) for x, b in zip(starts, starts[1:], strict=False)]
    assert a.samples["period"]["per"] == periods
    assert per["nominal_period_ns"] == 5 * MS  # the median period
    assert a.samples["jitter"]["per"] == [abs(p - 5 * MS) for p in periods]
    assert (per["jitter"]["p50"], per["jitter"]["p99"], per["jitter"]["max"]) == \
        (4 * MS, 4_500_000, 4_500_000)
    assert a.samples["response"]["per"] == [round(x * MS) for x in
                                            (1, 1, 5.5, 1.5, 5.5, 1.5, 5.5, 1.5)]
    assert (per["response"]["p50"], per["response"]["p99"], per["response"]["max"]) == \
        (1_500_000, 5_500_000, 5_500_000)
    assert per["latency"]["max"] == 4_500_000 and per["latency"]["min"] == 0
    assert per["execution"]["min"] == per["execution"]["max"] == MS
    assert per["deadline_misses"] == per["overruns"] == 3
    assert per["late_activations"] is None
    assert per["cpu_ns"] == 8 * MS
    hi = a.task("hi")
    assert hi["activations"] == 4 and hi["response"]["max"] == 4_500_000
    assert hi["deadline_misses"] == 0
    core1 = a.data["cores"][1]
    assert core1["busy_ns"] == 21_500_000  # 8 x 1 ms + 3 x 4.5 ms
    assert core1["load_pct"] == pytest.approx(100 * 21.5 / 39, abs=1e-3)


def test_expected_period_check(periodic_trace):
    a = analyze(periodic_trace, periods={"per": 5 * MS, "hi": 4 * MS})
    per = a.task("per")
    assert per["expected_period_ns"] == 5 * MS
    assert per["late_activations"] == 3  # the 9.5, 9 and 9 ms periods
    assert per["deadline_misses"] == 3  # the overruns; no other response exceeds 5 ms
    hi = a.task("hi")
    assert hi["late_activations"] == 3  # 10 ms periods against 4 ms expected
    assert hi["deadline_misses"] == 3  # 4.5 ms responses (the first job takes no time)
    tol = analyze(periodic_trace, periods={"per": 5 * MS}, tolerance_ns=4_400_000)
    assert tol.task("per")["late_activations"] == 1  # only the 9.5 ms period


def test_designed_cpu_load(load_trace):
    a = analyze(load_trace, window_ns=10 * MS)
    c0, c1 = a.data["cores"]
    assert abs(c0["load_pct"] - 25.0) < 1.0 and abs(c1["load_pct"] - 37.0) < 1.0
    assert c0["load_pct"] == 25.0 and c1["load_pct"] == 37.0  # exact, in fact
    assert c0["windows_pct"] == [25.0] * 10 and c1["windows_pct"] == [37.0] * 10
    assert a.task("w25")["cpu_pct"] == 25.0
    w = analyze(load_trace, window_ns=5 * MS)
    assert w.data["cores"][0]["windows_pct"] == [50.0, 0.0] * 10
    span = analyze(load_trace, span=(0, 5 * MS)).data["window"]
    assert [c["load_pct"] for c in span["cores"]] == [50.0, 74.0]


def test_designed_lock_hold_and_wait(locks_trace):
    a = analyze(locks_trace)
    m = a.lock("bus_lock")
    assert (m["kind"], m["takes"], m["contended"], m["timeouts"], m["failed"]) == \
        ("mutex", 2, 1, 1, 0)
    assert a.samples["lock_wait"]["bus_lock"] == [500 * US, 2 * MS]  # C's timeout, B's wait
    assert m["longest_wait"] == {"ns": 2 * MS, "task": "B", "at_ns": 1 * MS}
    assert (m["hold"]["n"], m["hold"]["min"], m["hold"]["max"]) == (2, 500 * US, 3 * MS)
    assert m["longest_hold"] == {"ns": 3 * MS, "task": "A", "at_ns": 0}
    assert m["holders"] == [{"task": "A", "holds": 1, "hold_ns": 3 * MS, "max_ns": 3 * MS},
                            {"task": "B", "holds": 1, "hold_ns": 500 * US, "max_ns": 500 * US}]
    s = a.lock("state_mux")
    assert (s["kind"], s["takes"], s["contended"]) == ("portmux", 2, 1)
    assert s["wait"]["max"] == 150 * US and s["longest_wait"]["task"] == "E"
    assert (s["hold"]["min"], s["hold"]["max"]) == (100 * US, 200 * US)
    crit = a.data["critical_sections"]
    assert crit["longest"] == {"ns": 200 * US, "mux": "state_mux", "task": "A", "at_ns": 5 * MS}
    off = {c["core"]: c for c in crit["interrupts_off"]}
    assert off[0]["longest"]["ns"] == 200 * US
    assert off[1]["longest"] == {"ns": 250 * US, "at_ns": 5_050_000, "task": "E",
                                 "mux": "state_mux"}
    b = a.task("B")
    assert b["longest_wait"] == {"ns": 2 * MS, "reason": "take", "object": "bus_lock",
                                 "at_ns": 1 * MS}


def test_bus_markers_queues(small_trace):
    a = analyze(small_trace[1])
    (bus,) = a.data["buses"]
    assert (bus["name"], bus["transactions"], bus["bytes"], bus["busy_ns"]) == \
        ("i2c0", 10, 30, 1 * MS)
    assert bus["utilization_pct"] == 5.0
    assert bus["longest"]["dur_ns"] == 100 * US and bus["longest"]["addr"] == "0x29"
    assert bus["by_addr"] == {"0x29": {"transactions": 10, "busy_ns": 1 * MS, "errors": 0}}
    (q,) = a.data["queues"]
    assert (q["name"], q["sends"], q["receives"], q["max_depth"]) == ("q", 10, 10, 1)
    step = [r for r in a.data["ranges"] if r["name"] == "step"][0]
    assert step["max"] == 300 * US and step["p50"] == 300 * US
    assert a.data["counters"] == [{"name": "steps", "samples": 10, "min": 1, "max": 10,
                                   "last": 10}]
    ctl = a.task("ctl")
    assert ctl["periodic"] and ctl["period"]["p50"] == 2 * MS and ctl["jitter"]["max"] == 0


def test_findings_and_json(periodic_trace):
    def crash():
        raise ValueError("boom")
    _, trace = record(crash, 5)
    a = analyze(trace)
    assert a.data["findings"][0]["kind"] == "crash"
    assert "boom" in a.data["findings"][0]["message"]
    again = json.loads(a.to_json())
    assert again == json.loads(json.dumps(a.data))
    assert analyze(periodic_trace).to_json() == analyze(periodic_trace).to_json()
