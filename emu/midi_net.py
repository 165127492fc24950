"""The host end of the robot's AppleMIDI session: timed MIDI messages for the firmware to read.

A stand-in for a DAW or controller on the network: ``inject(message, at_ms)`` queues a MIDI
channel message (its 1-3 bytes) to arrive at a virtual time; the firmware's AppleMIDI poll takes
every message that has arrived. The RTP-MIDI session handshake, clock sync and journal on UDP
5004/5005 are not emulated (the session counts as connected from the first message).
"""

from __future__ import annotations

import bisect
from typing import Any

NOTE_OFF, NOTE_ON, CONTROL_CHANGE, PITCH_BEND = 0x80, 0x90, 0xB0, 0xE0
MESSAGE_LEN = {NOTE_OFF: 3, NOTE_ON: 3, 0xA0: 3, CONTROL_CHANGE: 3, 0xC0: 2, 0xD0: 2,
               PITCH_BEND: 3}


def midi_bytes(kind: str, channel: int, a: int = 0, b: int = 0) -> bytes:
    """A channel message: kind note_on/note_off (note, velocity), cc (controller, value) or
    pitch_bend (a = bend -8192..8191); channel 1..16."""
    if not 1 <= channel <= 16:
        raise ValueError(f"MIDI channel {channel} is not 1..16")
    ch = channel - 1
    if kind == "pitch_bend":
        if not -8192 <= a <= 8191:
            raise ValueError(f"MIDI pitch bend {a} is not -8192..8191")
        v = a + 8192
        return bytes([PITCH_BEND | ch, v & 0x7F, v >> 7])
    status = {"note_on": NOTE_ON, "note_off": NOTE_OFF, "cc": CONTROL_CHANGE}.get(kind)
    if status is None:
        raise ValueError(f"MIDI message kind {kind!r} is not note_on, note_off, cc or pitch_bend")
    for name, v in (("data1", a), ("data2", b)):
        if not 0 <= v <= 127:
            raise ValueError(f"MIDI {kind} {name} {v} is not 0..127")
    return bytes([status | ch, a, b])


class MidiHost:
    """Messages from the host, each with its arrival time (ns), in arrival order."""

    def __init__(self, kernel: Any) -> None:
        self.kernel = kernel
        self._times: list[int] = []
        self._msgs: list[bytes] = []
        self._next = 0
        self.delivered = 0

    def inject(self, message: bytes, at_ms: float) -> None:
        """Queue ``message`` to arrive at ``at_ms`` of virtual time."""
        if not message or not message[0] & 0x80:
            raise ValueError(f"MIDI message {message!r} does not start with a status byte")
        t = round(at_ms * 1_000_000)
        i = bisect.bisect_right(self._times, t, lo=self._next)
        self._times.insert(i, t)
        self._msgs.insert(i, bytes(message))

    def arrived(self, now_ns: int) -> list[bytes]:
        """Every message that has arrived by ``now_ns`` and was not taken yet."""
        i = self._next
        if i >= len(self._times) or self._times[i] > now_ns:
            return []  # the poll's common case: nothing new
        j = bisect.bisect_right(self._times, now_ns, lo=self._next)
        out = self._msgs[self._next:j]
        self._next = j
        self.delivered += len(out)
        return out


def midi_host() -> MidiHost:
    """The running robot's MIDI host (``kernel.hw["midi"]``), created on first use."""
    from emu.board import board_device
    return board_device("midi", MidiHost)


__all__ = ["CONTROL_CHANGE", "MidiHost", "NOTE_OFF", "NOTE_ON", "PITCH_BEND", "midi_bytes",
           "midi_host"]
