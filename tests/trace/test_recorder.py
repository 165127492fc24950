"""The recorder and the .bbtrace format: lossless round trip, chunking, streaming, errors."""

from __future__ import annotations

import pytest

from emu import Kernel
from emu.freertos import cpu_us, esp_restart, vTaskDelay, xTaskCreatePinnedToCore
from emu.hooks import Monitor
from emu.kernel import Task
from emu.trace import Recorder, TraceError, load, markers, record
from emu.trace import format as F
from tests.trace import programs as P


class Log(Monitor):
    """Keeps every hook call the recorder stores, as plain values (the reference)."""

    def __init__(self) -> None:
        self.calls: list[tuple] = []

    @staticmethod
    def _o(o):
        if isinstance(o, Task):
            return ("notify", o.name)
        if isinstance(o, tuple):
            return ("notify", o[1].name)
        return getattr(o, "name", o)

    def switch(self, t, core, prev, nxt):
        self.calls.append(("switch", t, core, nxt.name))

    def task_state(self, t, task, state, reason, obj):
        self.calls.append(("state", t, task.name, state, reason,
                           None if obj is None else self._o(obj)))

    def api(self, t, actor, op, obj, ok, value):
        self.calls.append(("api", t, actor.name if actor else None, op, self._o(obj), bool(ok),
                           value if isinstance(value, int) else None))

    def wake(self, t, waker, obj, task):
        self.calls.append(("wake", t, waker.name if waker else None, self._o(obj), task.name))

    def event(self, t, actor, kind, fields):
        self.calls.append(("event", t, actor.name if actor else None, kind, dict(fields)))


def decoded(trace) -> list[tuple]:
    """The trace's records in the reference's terms."""
    T = lambda i: trace.tasks[i].name if i >= 0 else None  # noqa: E731
    O = lambda i: None if i < 0 else (  # noqa: E731
        ("notify", trace.objects[i].name[len("notify "):])
        if trace.objects[i].kind == "notify" else trace.objects[i].name)
    out = []
    boot_switches = 0
    for ev in trace.events():
        c = ev[0]
        if c == F.START:
            boot_switches = 2  # what each core runs at boot: no hook call for these
        elif c == F.SWITCH and boot_switches:
            boot_switches -= 1
        elif c == F.SWITCH:
            out.append(("switch", ev[1], ev[2], T(ev[3])))
        elif c == F.STATE:
            out.append(("state", ev[1], T(ev[2]), F.STATE_NAMES[ev[3]], trace.s(ev[4]), O(ev[5])))
        elif c == F.API:
            out.append(("api", ev[1], T(ev[2]), trace.s(ev[3]), O(ev[4]), bool(ev[5]),
                        None if ev[6] == F.NONE else ev[6]))
        elif c == F.WAKE:  # a wake makes its task ready: the kernel's STATE is not stored
            out.append(("wake", ev[1], T(ev[2]), O(ev[3]), T(ev[4])))
            out.append(("state", ev[1], T(ev[4]), "ready", None, None))
        elif c == F.EVENT:
            out.append(("event", ev[1], T(ev[2]), ev[3], ev[4]))
    return out


def _run(prog, until, *monitors):
    k = Kernel(seed=0, monitors=list(monitors))
    k.run(prog, until_ms=until)
    k.close()
    return k


def test_round_trip_matches_every_hook_call():
    log, rec = Log(), Recorder(chunk_words=64)  # many small chunks
    _run(P.small_known, 20, log, rec)
    trace = rec.close()
    assert decoded(trace) == log.calls
    assert len(log.calls) > 200
    assert len(trace._chunks) > 10
    assert trace.end_ns == 20_000_000
    assert {"ctl", "io", "rx", "main", "IDLE0", "IDLE1"} <= set(trace.task_labels)
    assert {(o.kind, o.name) for o in trace.objects} >= {("queue", "q"), ("binary", "sem")}


def test_file_and_memory_are_byte_identical(tmp_path):
    path = tmp_path / "a.bbtrace"
    r1 = Recorder(path)
    _run(P.small_known, 20, r1)
    r1.close()
    r2 = Recorder()
    _run(P.small_known, 20, r2)
    r2.close()
    data = path.read_bytes()
    assert data == r2._out.getvalue()
    assert data.startswith(F.MAGIC)
    assert list(load(path).events()) == list(r2.close().events())


def test_uncompressed_chunks_read_back_the_same():
    a, b = Recorder(level=0), Recorder()
    _run(P.small_known, 10, a)
    _run(P.small_known, 10, b)
    assert list(a.close().events()) == list(b.close().events())


def test_names_registered_after_first_use_are_final():
    from emu.freertos import vQueueAddToRegistry, xQueueCreate, xQueueSend

    def prog():
        q = xQueueCreate(2, 0)
        xQueueSend(q, 1, 0)
        vQueueAddToRegistry(q, "late_name")
        xQueueSend(q, 2, 0)
    _, trace = record(prog, 5)
    assert [o.name for o in trace.objects if o.kind == "queue"] == ["late_name"]


def test_restart_starts_a_new_boot():
    def prog():
        from emu.kernel import current_kernel
        if current_kernel().boot_count == 0:
            def t(_):
                cpu_us(100)
                esp_restart()
            xTaskCreatePinnedToCore(t, "worker", 2048, None, 2, None, 0)
        else:
            def u(_):
                while True:
                    vTaskDelay(10)
            xTaskCreatePinnedToCore(u, "worker", 2048, None, 2, None, 0)
    _, trace = record(prog, 30)
    assert "worker" in trace.task_labels and "worker@boot1" in trace.task_labels
    assert [ev[2] for ev in trace.events() if ev[0] == F.START] == [0, 1]
    from emu.trace import analyze
    a = analyze(trace)
    assert a.data["run"]["boots"] == 2
    assert a.task("worker")["cpu_ns"] == 100_000 and a.task("worker@boot1")["activations"] >= 2


def test_field_values_round_trip():
    class Odd:
        def __repr__(self):
            return "odd"

    def prog():
        from emu.kernel import current_kernel
        k = current_kernel()
        k.event("thing", i=-5, big=1 << 70, s="x", f=0.25, b=True, n=None, task=k.current_task,
                o=Odd(), raw=b"\x01\x02")
    _, trace = record(prog, 1)
    (ev,) = [e for e in trace.events() if e[0] == F.EVENT and e[3] == "thing"]
    assert ev[4] == {"i": -5, "big": 1 << 70, "s": "x", "f": 0.25, "b": True, "n": None,
                     "task": "main", "o": "odd", "raw": "0102"}


def test_signal_values_round_trip():
    import numpy as np

    class Odd:
        def __repr__(self):
            return "odd"

    def prog():
        for v in (0.125, 3, True, np.float64(1.5), Odd()):
            markers.signal("s", v)
    _, trace = record(prog, 1)
    got = [e[4] for e in trace.events() if e[0] == F.EVENT and e[3] == "signal"]
    assert got == [{"name": "s", "value": v} for v in (0.125, 3, True, 1.5, "odd")]
    assert type(got[3]["value"]) is float


def test_markers_are_free_without_a_run_or_a_monitor():
    markers.instant("nothing")  # outside a run: no kernel, no error
    with markers.span("nothing"):
        pass
    seen = []

    def prog():
        markers.instant("x")
        seen.append(True)
    k = _run(prog, 1)
    assert seen and k.monitors == ()


@pytest.mark.parametrize("damage, message", [
    (lambda b: b"NOTATRACE" + b[9:], "bad magic"),
    (lambda b: b[:-10], "truncated"),
    (lambda b: b[:len(b) // 2], "truncated"),
    (lambda b: b[:40] + bytes([b[40] ^ 0xFF]) + b[41:], "corrupt"),
    (lambda b: b[:8] + b"\x09\x00\x00\x00" + b[12:], "version 9"),
    (lambda b: b"", "bad magic"),
])
def test_damaged_files_give_a_clear_error(tmp_path, small_trace, damage, message):
    src = tmp_path / "ok.bbtrace"
    r = Recorder(src)
    _run(P.small_known, 5, r)
    r.close()
    bad = tmp_path / "bad.bbtrace"
    bad.write_bytes(damage(src.read_bytes()))
    with pytest.raises(TraceError, match=message):
        list(load(bad).events())


def test_missing_file_is_a_trace_error(tmp_path):
    with pytest.raises(TraceError, match="cannot read"):
        load(tmp_path / "nope.bbtrace")


def test_export_by_extension(tmp_path):
    from emu.trace import export_by_extension
    rec = Recorder()
    _run(P.small_known, 5, rec)
    for name in ("a.pftrace", "a.json", "a.vcd", "a.bbtrace"):
        assert (tmp_path / name).exists() is False
        export_by_extension(rec, str(tmp_path / name))
        assert (tmp_path / name).stat().st_size > 0
    assert list(load(tmp_path / "a.bbtrace").events()) == list(rec.close().events())
    with pytest.raises(ValueError, match="cannot tell the trace format"):
        export_by_extension(rec, str(tmp_path / "a.txt"))


def test_priority_inheritance_is_recorded():
    from emu.freertos import (
        portMAX_DELAY,
        vTaskDelay,
        xSemaphoreCreateMutex,
        xSemaphoreGive,
        xSemaphoreTake,
    )

    def prog():
        m = xSemaphoreCreateMutex()

        def low(_):
            xSemaphoreTake(m, portMAX_DELAY)
            cpu_us(2000)
            xSemaphoreGive(m)
            while True:
                vTaskDelay(100)

        def high(_):
            vTaskDelay(1)
            xSemaphoreTake(m, portMAX_DELAY)
            while True:
                vTaskDelay(100)
        xTaskCreatePinnedToCore(low, "low", 2048, None, 2, None, 1)
        xTaskCreatePinnedToCore(high, "high", 2048, None, 6, None, 1)
    _, trace = record(prog, 5)
    low = trace.task_labels.index("low")
    prios = [(ev[1], ev[3]) for ev in trace.events() if ev[0] == F.PRIO and ev[2] == low]
    assert prios == [(1_000_000, 6), (2_000_000, 2)]  # boosted while high waits, then back


def test_attach_during_a_run():
    rec = Recorder()

    def prog():
        from emu.kernel import current_kernel

        def worker(_):
            vTaskDelay(2)
            current_kernel().attach(rec)
            while True:
                cpu_us(100)
                vTaskDelay(1)
        xTaskCreatePinnedToCore(worker, "late", 2048, None, 2, None, 0)
    _run(prog, 6, )
    trace = rec.close()
    assert "late" in trace.task_labels
    switches = [ev for ev in trace.events() if ev[0] == F.SWITCH]
    assert switches and all(ev[3] >= 0 for ev in switches)


class _Expanded(Recorder):
    """A recorder storing each I/O wait as the four records it stands for (the reference)."""

    io_wait = Monitor.io_wait


def _io_prog(boost: bool):
    """"io" (core 0) does I/O waits with nothing else due; with ``boost`` a higher-priority
    task on core 1 waits on the mutex "io" holds, so "io" waits at an inherited priority."""
    from emu.freertos import portMAX_DELAY, xSemaphoreCreateMutex, xSemaphoreGive, xSemaphoreTake
    from emu.kernel import current_kernel

    def prog():
        m = xSemaphoreCreateMutex()

        def io(_):
            while True:
                xSemaphoreTake(m, portMAX_DELAY)
                for _ in range(6):
                    current_kernel().block_ns(200_000, "i2c", "bus0")
                    cpu_us(50)
                xSemaphoreGive(m)
                vTaskDelay(1)

        def high(_):
            while True:
                vTaskDelay(1)
                xSemaphoreTake(m, portMAX_DELAY)
                xSemaphoreGive(m)
        xTaskCreatePinnedToCore(io, "io", 2048, None, 2, None, 0)
        if boost:
            xTaskCreatePinnedToCore(high, "high", 2048, None, 6, None, 1)
    return prog


@pytest.mark.parametrize("boost", [False, True])
def test_io_wait_is_stored_as_one_record_and_reads_back_as_four(boost):
    log, compact, expanded = Log(), Recorder(), _Expanded()
    _run(_io_prog(boost), 10, log, compact, expanded)
    a, b = compact.close(), expanded.close()
    assert list(a.events()) == list(b.events())
    assert decoded(a) == log.calls
    io = a.task_labels.index("io")
    waits = [ev for ev in a.events() if ev[0] == F.STATE and ev[2] == io and a.s(ev[4]) == "i2c"]
    assert len(waits) >= 20
    # each fast-path wait: 8 words instead of 16 (blocked 5, switch 4, ready 3, switch 4)
    assert compact.n_words <= expanded.n_words - 6 * len(waits)
    if boost:
        assert any(ev[0] == F.PRIO and ev[2] == io and ev[3] == 6 for ev in a.events())


class _GenericI2C(Recorder):
    """A recorder storing each i2c transaction as a generic EVENT with a field dict."""

    i2c = Monitor.i2c


def test_i2c_transactions_are_stored_in_words_and_read_back_as_events(tmp_path):
    from emu.trace import analyze, export_chrome_json

    log, compact, generic = Log(), Recorder(), _GenericI2C()
    _run(P.small_known, 20, log, compact, generic)
    a, b = compact.close(), generic.close()
    assert decoded(a) == decoded(b) == log.calls  # (strings are numbered in another order)
    assert analyze(a).to_json() == analyze(b).to_json()
    export_chrome_json(a, tmp_path / "a.json")
    export_chrome_json(b, tmp_path / "b.json")
    assert (tmp_path / "a.json").read_bytes() == (tmp_path / "b.json").read_bytes()
    i2c = [ev for ev in a.events() if ev[0] == F.EVENT and ev[3] == "i2c"]
    assert len(i2c) >= 5
    assert i2c[0][4] == {"bus": "i2c0", "addr": 0x29, "rw": "w", "nbytes": 3,
                         "start_ns": i2c[0][1], "dur_ns": 100_000, "result": "ok"}
    assert list(i2c[0][4]) == list(F.I2C_FIELDS)


class _GenericMarkers(Recorder):
    """A recorder storing ranges and signals as generic EVENTs with field dicts."""

    range = Monitor.range
    signal = Monitor.signal


def test_ranges_and_signals_read_back_as_the_generic_events():
    def prog():
        for n in range(3):
            with markers.span("outer"):
                with markers.span("inner", n=n):  # with arguments: a generic event
                    markers.signal("duty", n * 0.5)
                cpu_us(10)
    log, compact, generic = Log(), Recorder(), _GenericMarkers()
    _run(prog, 2, log, compact, generic)
    a, b = compact.close(), generic.close()
    assert decoded(a) == decoded(b) == log.calls
    ranges = [(e[4]["name"], e[4]["phase"]) for e in a.events()
              if e[0] == F.EVENT and e[3] == "range"]
    assert ranges == [("outer", "begin"), ("inner", "begin"), ("inner", "end"),
                      ("outer", "end")] * 3


class _Version1(Recorder):
    """A recorder writing only the records format version 1 has."""

    io_wait, i2c, signal, range = Monitor.io_wait, Monitor.i2c, Monitor.signal, Monitor.range


def test_version_1_files_still_read(tmp_path):
    import struct

    rec = _Version1(tmp_path / "v2.bbtrace")
    _run(P.small_known, 10, rec)
    trace = rec.close()
    data = (tmp_path / "v2.bbtrace").read_bytes()
    head_len = struct.unpack_from("<I", data, len(F.MAGIC) + 4)[0]
    head = data[len(F.MAGIC) + 8:len(F.MAGIC) + 8 + head_len].replace(b'"version":2',
                                                                       b'"version":1')
    old = F.MAGIC + struct.pack("<II", 1, len(head)) + head + data[len(F.MAGIC) + 8 + head_len:]
    (tmp_path / "v1.bbtrace").write_bytes(old)
    v1 = load(tmp_path / "v1.bbtrace")
    assert v1.version == 1 and trace.version == F.VERSION == 2
    assert list(v1.events()) == list(trace.events())


def test_monitors_without_blocked_see_the_blocked_state_before_the_switch():
    class Watch(Monitor):
        def __init__(self) -> None:
            self.k = None
            self.still_current: list[bool] = []

        def on_start(self, kernel):
            self.k = kernel

        def task_state(self, t, task, state, reason, obj):
            if state == "blocked":
                self.still_current.append(any(c.current is task for c in self.k.cores))

    watch, rec = Watch(), Recorder()
    _run(_io_prog(True), 10, rec, watch)
    trace = rec.close()
    assert len(watch.still_current) > 20 and all(watch.still_current)
    log = Log()
    _run(_io_prog(True), 10, log)
    assert decoded(trace) == log.calls
