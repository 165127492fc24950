"""Perfetto protobuf export: the timeline's tracks as TrackEvent tracks, for ui.perfetto.dev.

Built with the ``perfetto`` package's ``TraceProtoBuilder``, a batch of packets at a time: a
serialized Trace is the concatenation of its packets, so writing batch after batch streams one
valid trace and a long run never sits in memory. One root track holds a group per
:data:`~emu.trace.timeline.GROUPS` entry in that order; slice names are interned on one packet
sequence; flows (``flow_ids`` / ``terminating_flow_ids``) join a give to the run it woke.
"""

from __future__ import annotations

import os
from typing import IO, Any

from perfetto.protos.perfetto.trace import perfetto_trace_pb2 as pb
from perfetto.trace_builder.proto_builder import TraceProtoBuilder

from emu.trace.reader import Trace
from emu.trace.timeline import BEGIN, COUNTER, END, GROUP_RANK, GROUPS, INSTANT, TRACK, Timeline

SEQ_ID = 1
BATCH = 2048  # packets per serialized batch
ROOT_UUID = 1
_GROUP_UUID0 = 2
_TRACK_UUID0 = 1000
_TE = pb.TrackEvent


def _annotate(te: Any, args: dict[str, Any]) -> None:
    for k, v in args.items():
        a = te.debug_annotations.add()
        a.name = k
        if isinstance(v, bool):
            a.bool_value = v
        elif isinstance(v, int) and -(1 << 63) <= v < (1 << 63):
            a.int_value = v
        elif isinstance(v, float):
            a.double_value = v
        else:
            a.string_value = str(v)


class _Writer:
    """Packet factory with interned event names on one trusted sequence, written in batches."""

    def __init__(self, f: IO[bytes]) -> None:
        self.f = f
        self.b = TraceProtoBuilder()
        self.n = 0
        self.names: dict[str, int] = {}
        self.first = True

    def flush(self) -> None:
        if self.n:
            self.f.write(self.b.serialize())
            self.b = TraceProtoBuilder()
            self.n = 0

    def packet(self, t: int | None = None) -> Any:
        if self.n >= BATCH:
            self.flush()
        self.n += 1
        p = self.b.add_packet()
        p.trusted_packet_sequence_id = SEQ_ID
        if t is not None:
            p.timestamp = t
        if self.first:
            p.sequence_flags = pb.TracePacket.SEQ_INCREMENTAL_STATE_CLEARED
            self.first = False
        return p

    def event(self, t: int, track_uuid: int, typ: int, name: str | None = None) -> tuple[Any, Any]:
        p = self.packet(t)
        p.sequence_flags |= pb.TracePacket.SEQ_NEEDS_INCREMENTAL_STATE
        te = p.track_event
        te.type = typ
        te.track_uuid = track_uuid
        if name is not None:
            iid = self.names.get(name)
            if iid is None:
                iid = len(self.names) + 1
                self.names[name] = iid
                n = p.interned_data.event_names.add()
                n.iid = iid
                n.name = name
            te.name_iid = iid
        return p, te

    def descriptor(self, uuid: int, name: str, parent: int | None = None, rank: int = 0,
                   explicit: bool = False, counter: bool = False) -> None:
        p = self.packet()
        d = p.track_descriptor
        d.uuid = uuid
        d.name = name
        if parent is not None:
            d.parent_uuid = parent
            d.sibling_order_rank = rank
        if explicit:
            d.child_ordering = pb.TrackDescriptor.EXPLICIT
        if counter:
            d.counter.unit_name = "%" if name.endswith("%") else ""


def export_perfetto(trace: Trace, path: str | os.PathLike, *, load_bin_ns: int = 1_000_000,
                    title: str | None = None) -> str:
    """Write ``trace`` as a Perfetto protobuf trace to ``path``; returns the path."""
    path = os.fspath(path)
    groups = dict(GROUPS)
    with open(path, "wb") as f:
        w = _Writer(f)
        seed = trace.meta.get("seed")
        w.descriptor(ROOT_UUID, title or f"BugBot emu (seed {seed})", explicit=True)
        made: set[str] = set()
        for item in Timeline(trace, load_bin_ns).items():
            kind = item[0]
            if kind == BEGIN:
                _, t, tid, name, args, flows = item
                _, te = w.event(t, _TRACK_UUID0 + tid, _TE.TYPE_SLICE_BEGIN, name)
                if args:
                    _annotate(te, args)
                if flows:
                    te.terminating_flow_ids.extend(flows)
            elif kind == END:
                w.event(item[1], _TRACK_UUID0 + item[2], _TE.TYPE_SLICE_END)
            elif kind == INSTANT:
                _, t, tid, name, args, flows = item
                _, te = w.event(t, _TRACK_UUID0 + tid, _TE.TYPE_INSTANT, name)
                if args:
                    _annotate(te, args)
                if flows:
                    te.flow_ids.extend(flows)
            elif kind == COUNTER:
                _, t, tid, value = item
                _, te = w.event(t, _TRACK_UUID0 + tid, _TE.TYPE_COUNTER)
                if isinstance(value, int) and -(1 << 63) <= value < (1 << 63):
                    te.counter_value = value
                else:
                    te.double_counter_value = float(value)
            elif kind == TRACK:
                _, tid, group, name, tkind, _key, rank = item
                if group not in made:
                    made.add(group)
                    w.descriptor(_GROUP_UUID0 + GROUP_RANK[group], groups[group], ROOT_UUID,
                                 GROUP_RANK[group], explicit=True)
                w.descriptor(_TRACK_UUID0 + tid, name, _GROUP_UUID0 + GROUP_RANK[group], rank,
                             counter=tkind == "counter")
        w.flush()
    return path
