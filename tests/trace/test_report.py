"""The report: text tables, JSON, PNG plots."""

from __future__ import annotations

import json

from emu.trace import analyze
from emu.trace.report import fmt_ns, json_report, plot_timeline, text_report, write_pngs

PNG = b"\x89PNG\r\n\x1a\n"


def test_fmt_ns():
    assert [fmt_ns(v) for v in (None, 0, 150, 1500, 150_000, 1_250_000, 2_000_000_000)] == \
        ["-", "0", "150 ns", "1.5 µs", "150 µs", "1.25 ms", "2 s"]


def test_text_report_sections(locks_trace):
    text = text_report(analyze(locks_trace, span=(0, 5_000_000)))
    for title in ("Cores", "Tasks", "Locks", "Interrupts off", "Longest critical section",
                  "Window 0 .. 5 ms"):
        assert title in text
    assert "bus_lock" in text and "3 ms (A)" in text and "2 ms (take bus_lock)" in text


def test_json_report_is_the_analysis(periodic_trace):
    a = analyze(periodic_trace)
    assert json.loads(json_report(a)) == json.loads(a.to_json())


def test_pngs(tmp_path, periodic_trace, locks_trace):
    paths = write_pngs(periodic_trace, analyze(periodic_trace), tmp_path / "p")
    assert [p.rsplit("/", 1)[1] for p in paths] == ["timeline.png", "jitter.png"]
    for p in paths:
        assert open(p, "rb").read(8) == PNG
    paths = write_pngs(locks_trace, analyze(locks_trace), tmp_path / "l", window=(0, 6_000_000))
    assert paths[-1].endswith("lock_waits.png")
    a, b = tmp_path / "a.png", tmp_path / "b.png"
    plot_timeline(periodic_trace, str(a), (10_000_000, 20_000_000))
    plot_timeline(periodic_trace, str(b), (10_000_000, 20_000_000))
    assert a.read_bytes() == b.read_bytes()
