"""The Perfetto export parses back with the perfetto protos and holds the expected tracks,
slices, counters and flows of the small known program."""

from __future__ import annotations

from collections import defaultdict

import pytest
from perfetto.protos.perfetto.trace import perfetto_trace_pb2 as pb

from emu.trace import export_perfetto

MS = 1_000_000
TE = pb.TrackEvent


def parse(path):
    """(tracks {uuid: (name, parent, is_counter)}, events [(ts, uuid, type, name, te)])."""
    trace = pb.Trace.FromString(path.read_bytes())
    tracks, names, events = {}, {}, []
    cleared = False
    last_ts = 0
    for p in trace.packet:
        assert p.trusted_packet_sequence_id == 1
        if p.sequence_flags & pb.TracePacket.SEQ_INCREMENTAL_STATE_CLEARED:
            cleared = True
        if p.HasField("track_descriptor"):
            d = p.track_descriptor
            assert d.uuid not in tracks
            assert not d.HasField("parent_uuid") or d.parent_uuid in tracks
            tracks[d.uuid] = (d.name, d.parent_uuid if d.HasField("parent_uuid") else None,
                              d.HasField("counter"))
        for n in p.interned_data.event_names:
            assert n.iid not in names
            names[n.iid] = n.name
        if p.HasField("track_event"):
            assert cleared and p.sequence_flags & pb.TracePacket.SEQ_NEEDS_INCREMENTAL_STATE
            te = p.track_event
            assert te.track_uuid in tracks, "event before its track descriptor"
            assert p.timestamp >= last_ts, "packets out of time order"
            last_ts = p.timestamp
            name = names[te.name_iid] if te.name_iid else None
            events.append((p.timestamp, te.track_uuid, te.type, name, te))
    return tracks, events


@pytest.fixture(scope="module")
def parsed(small_trace, tmp_path_factory):
    path = tmp_path_factory.mktemp("pf") / "small.pftrace"
    export_perfetto(small_trace[1], path)
    return parse(path)


def by_name(tracks):
    return {name: uuid for uuid, (name, _p, _c) in tracks.items()}


def slices(events, uuid):
    """Complete slices (start, dur, name, depth) of a track, checking proper nesting."""
    stack, out = [], []
    for ts, u, typ, name, _te in events:
        if u != uuid:
            continue
        if typ == TE.TYPE_SLICE_BEGIN:
            stack.append((ts, name))
        elif typ == TE.TYPE_SLICE_END:
            assert stack, "END without BEGIN"
            start, nm = stack.pop()
            out.append((start, ts - start, nm, len(stack)))
    assert not stack, "unclosed slice"
    return sorted(out)


def test_tracks(parsed):
    tracks, _ = parsed
    names = by_name(tracks)
    for want in ("Core 0", "Core 1", "ctl (prio 4, core 1)", "io (prio 3, core 0)",
                 "rx (prio 2, core 0)", "Core 0 load %", "Core 1 load %", "q depth",
                 "sem count", "i2c0", "led", "steps", "ctl markers", "io markers",
                 "Cores (running task)", "Tasks (state)", "Buses"):
        assert want in names, want
    root = [u for u, (_n, parent, _c) in tracks.items() if parent is None]
    assert len(root) == 1
    for counter in ("Core 1 load %", "q depth", "sem count", "led", "steps"):
        assert tracks[names[counter]][2]
    assert not tracks[names["Core 1"]][2]


def test_core_and_task_slices(parsed):
    tracks, events = parsed
    names = by_name(tracks)
    core1 = slices(events, names["Core 1"])
    # ctl runs 300 µs every 2 ms; at 20 ms (the end of the run) it has just started
    assert core1 == [(k * 2 * MS, 300_000, "ctl", 0) for k in range(10)] + [(20 * MS, 0, "ctl", 0)]
    ctl = slices(events, names["ctl (prio 4, core 1)"])
    running = [s for s in ctl if s[2] == "Running"]
    assert [s[:2] for s in running] == [(k * 2 * MS, 300_000) for k in range(10)] + [(20 * MS, 0)]
    blocked = [s for s in ctl if s[2].startswith("Blocked")]
    assert blocked[0][:3] == (300_000, 1_700_000, "Blocked: delay_until")
    for uuid, (_name, _p, is_counter) in tracks.items():
        if not is_counter:
            slices(events, uuid)  # every track nests properly


def test_bus_markers_and_counters(parsed):
    tracks, events = parsed
    names = by_name(tracks)
    bus = slices(events, names["i2c0"])
    assert bus == [(300_000 + k * 2 * MS, 100_000, "W 0x29 3B", 0) for k in range(10)]
    steps = slices(events, names["ctl markers"])
    assert steps == [(k * 2 * MS, 300_000, "step", 0) for k in range(10)] + \
        [(20 * MS, 0, "step", 0)]

    def values(track):
        return [(ts, te.double_counter_value if te.HasField("double_counter_value")
                 else te.counter_value)
                for ts, u, typ, _n, te in events if u == names[track]
                and typ == TE.TYPE_COUNTER]
    load = values("Core 1 load %")
    assert load[:4] == [(0, 30.0), (MS, 0.0), (2 * MS, 30.0), (3 * MS, 0.0)]
    assert values("q depth")[:4] == [(300_000, 1), (300_000, 0), (2_300_000, 1), (2_300_000, 0)]
    assert values("sem count")[:2] == [(300_000, 1), (300_000, 0)]
    assert [v for _, v in values("steps")] == list(range(1, 11))
    assert [v for _, v in values("led")][:3] == [1.0, 0.0, 1.0]


def test_flows_join_a_give_to_the_run_it_woke(parsed):
    tracks, events = parsed
    names = by_name(tracks)
    src = {fid: (ts, u, n) for ts, u, typ, n, te in events for fid in te.flow_ids}
    dst = {fid: (ts, u, n) for ts, u, typ, n, te in events for fid in te.terminating_flow_ids}
    assert dst and set(dst) <= set(src)
    io = names["io (prio 3, core 0)"]
    wakes_io = [fid for fid, (ts, u, n) in src.items() if n == "Wake io"]
    assert len(wakes_io) == 10
    for fid in wakes_io:
        ts, u, _ = dst[fid]
        assert u == io and ts == src[fid][0]  # io runs at once on its idle core
    per_track = defaultdict(int)
    for _ts, u, _t, _n, _te in events:
        per_track[u] += 1
    assert per_track[names["Core 0"]] > 0


def test_deterministic(small_trace, tmp_path):
    a, b = tmp_path / "a.pftrace", tmp_path / "b.pftrace"
    export_perfetto(small_trace[1], a)
    export_perfetto(small_trace[1], b)
    assert a.read_bytes() == b.read_bytes()
