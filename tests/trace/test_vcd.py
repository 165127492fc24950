"""The VCD parses back (pyvcd's reader) and its value changes match the run."""

from __future__ import annotations

from collections import defaultdict

import pytest
from vcd.reader import TokenKind, tokenize

from emu.trace import export_vcd

MS = 1_000_000


def read_vcd(path):
    """{scoped name: [(t, value), ...]} from a VCD file."""
    names, changes, scope, t = {}, defaultdict(list), [], 0
    with open(path, "rb") as f:
        for tok in tokenize(f):
            if tok.kind is TokenKind.SCOPE:
                scope.append(tok.scope.ident)
            elif tok.kind is TokenKind.UPSCOPE:
                scope.pop()
            elif tok.kind is TokenKind.VAR:
                names[tok.var.id_code] = ".".join(scope + [tok.var.reference])
            elif tok.kind is TokenKind.TIMESCALE:
                assert (int(tok.timescale.magnitude), tok.timescale.unit.value) == (1, "ns")
            elif tok.kind is TokenKind.CHANGE_TIME:
                t = tok.time_change
            elif tok.kind in (TokenKind.CHANGE_SCALAR, TokenKind.CHANGE_VECTOR,
                              TokenKind.CHANGE_REAL):
                v = tok.scalar_change if tok.kind is TokenKind.CHANGE_SCALAR else (
                    tok.vector_change if tok.kind is TokenKind.CHANGE_VECTOR else tok.real_change)
                changes[names[v.id_code]].append((t, v.value))
    return names, changes


def levels(changes):
    """Collapse same-time changes to the last one and drop repeats: the visible waveform."""
    out = []
    for t, v in changes:
        if out and out[-1][0] == t:
            out[-1] = (t, v)
        else:
            out.append((t, v))
    dedup = []
    for t, v in out:
        if not dedup or dedup[-1][1] != v:
            dedup.append((t, v))
    return dedup


@pytest.fixture(scope="module")
def vcd(small_trace, tmp_path_factory):
    path = tmp_path_factory.mktemp("vcd") / "small.vcd"
    export_vcd(small_trace[1], path)
    return read_vcd(path)


def test_variables(vcd):
    names, _ = vcd
    want = {"bugbot.tasks.ctl", "bugbot.tasks.io", "bugbot.tasks.rx", "bugbot.tasks.main",
            "bugbot.cores.core0_busy", "bugbot.cores.core1_busy", "bugbot.cores.core1_irq_off",
            "bugbot.buses.i2c0_busy", "bugbot.signals.led"}
    assert want <= set(names.values())


def test_task_and_bus_waveforms_match_the_run(vcd):
    _, ch = vcd
    ctl = levels(ch["bugbot.tasks.ctl"])
    expect = [(0, "1")]
    for k in range(10):  # the run ends at 20 ms, the instant ctl starts again
        expect += [(k * 2 * MS + 300_000, "0")] + ([((k + 1) * 2 * MS, "1")] if k < 9 else [])
    assert ctl == expect
    bus = levels(ch["bugbot.buses.i2c0_busy"])
    want = [(0, "0")]
    for k in range(10):
        want += [(k * 2 * MS + 300_000, "1"), (k * 2 * MS + 400_000, "0")]
    assert bus == want
    core1 = levels(ch["bugbot.cores.core1_busy"])
    assert core1[:3] == [(0, "1"), (300_000, "0"), (2 * MS, "1")]


def test_signal_values(vcd):
    _, ch = vcd
    led = levels(ch["bugbot.signals.led"])
    want = [(0, "0")]
    for k in range(10):
        want.append((k * 2 * MS + 400_000, "1" if k % 2 == 0 else "0"))
    assert led == want


def test_deterministic(small_trace, tmp_path):
    a, b = tmp_path / "a.vcd", tmp_path / "b.vcd"
    export_vcd(small_trace[1], a)
    export_vcd(small_trace[1], b)
    assert a.read_bytes() == b.read_bytes()
