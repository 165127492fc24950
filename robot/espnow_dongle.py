"""A host ESP-NOW dongle on the emulated air: scenario ``espnow`` entries become frames.

protocol-ws.md section 6. Each entry is built at its time: the 11-byte header with the target
device id, the auth block (pairing key, the session token of the last CLAIM_ACK this MAC got;
the robot never checks the token) for BLINK/CLAIM/COMMAND/HEARTBEAT/RELEASE, and the payload.
An entry that names no ``device_id``/``pairing_key`` uses the robot's own from its running
config, as a host provisioned from the robot's ``ESPNOW_INIT`` line has them. What the robot
answers is in ``air.outbox``; `decode_replies` turns it into frames.
"""

from __future__ import annotations

from typing import Any

from emu.espnow_air import AirFrame, EspNowAir
from services.config.app_config import consumer_hex_id
from services.net.espnow_protocol import (
    CommandSub,
    EspNowCommand,
    EspNowFrame,
    MsgType,
    decode_frame,
)
from services.net.rejection import Rejected

MSG_TYPES = {"probe": MsgType.PROBE, "blink": MsgType.BLINK, "claim": MsgType.CLAIM,
             "command": MsgType.COMMAND, "heartbeat": MsgType.HEARTBEAT,
             "release": MsgType.RELEASE}
SUB_TYPES = {"drive": CommandSub.DRIVE, "drive_vec": CommandSub.DRIVE_VEC,
             "stop": CommandSub.STOP, "led": CommandSub.LED, "servo": CommandSub.SERVO,
             "buzzer": CommandSub.BUZZER, "read": CommandSub.READ, "photo": CommandSub.PHOTO}
DONGLE_ID = bytes.fromhex("d0d0d0d0d0d0d0d0")  # CLAIM's dongle_id (the robot ignores it)


def _float_args(sub: CommandSub, args: tuple[Any, ...]) -> tuple[Any, ...]:
    if sub == CommandSub.DRIVE:
        return (int(args[0]), float(args[1]))
    if sub == CommandSub.DRIVE_VEC:
        return tuple(float(a) for a in args)
    if sub == CommandSub.SERVO:
        return (int(args[0]), float(args[1]))
    return tuple(int(a) for a in args)


class Dongle:
    """Host dongles (one per source MAC) sending on ``air``; ``firmware()`` gives the robot's."""

    def __init__(self, air: EspNowAir, firmware: Any) -> None:
        self.air = air
        self.firmware = firmware
        self.tokens: dict[bytes, int] = {}
        self.sent: list[tuple[int, bytes, bytes]] = []
        air.listeners.append(self._heard)

    def _heard(self, f: AirFrame) -> None:
        got = decode_frame(f.data)
        if isinstance(got, Rejected) or got.type != MsgType.CLAIM_ACK:
            return
        fields = got.fields()
        if not isinstance(fields, Rejected) and fields["result"] == 0:
            self.tokens[f.dst] = int(fields["session_token"])

    def _robot_ids(self) -> tuple[str, str]:
        fw = self.firmware()
        if fw is None:
            return "", ""
        s = fw.runtime_cfg.system
        return s.device_id, s.pairing_key

    def frame(self, entry: Any) -> bytes:
        """The bytes a scenario ``EspNowMessage`` puts on the air (built now)."""
        dev_text, key_text = self._robot_ids()
        dev = consumer_hex_id(entry.device_id if entry.device_id is not None else dev_text)
        key = consumer_hex_id(entry.pairing_key if entry.pairing_key is not None else key_text)
        mac = bytes.fromhex(entry.mac)
        ftype = MSG_TYPES[entry.msg]
        payload = b""
        if ftype == MsgType.CLAIM:
            payload = DONGLE_ID
        elif ftype == MsgType.COMMAND:
            sub = SUB_TYPES[entry.sub]
            payload = EspNowCommand(sub, _float_args(sub, tuple(entry.args))).pack()
        token = 0 if ftype in (MsgType.CLAIM, MsgType.BLINK) else self.tokens.get(mac, 0)
        return EspNowFrame(ftype, dev, payload, key, token).pack()

    def send(self, entry: Any) -> None:
        """Build ``entry`` now and put it on the air at once."""
        data = self.frame(entry)
        self.sent.append((self.air.k.now_ns, bytes.fromhex(entry.mac), data))
        self.air.transmit(data, entry.mac)

    def schedule(self, entry: Any, at_ms: float) -> None:
        """Send ``entry`` at virtual time ``at_ms`` (built then, with the ids of that moment)."""
        self.air.k.call_at(int(round(at_ms * 1e6)), self.send, entry, waker=True)


def decode_replies(air: EspNowAir, mac: str | bytes | None = None) -> list[tuple[int, EspNowFrame]]:
    """The robot's frames to ``mac`` (and broadcasts), decoded, with their send times."""
    out: list[tuple[int, EspNowFrame]] = []
    for f in air.sent_to(mac):
        got = decode_frame(f.data)
        if not isinstance(got, Rejected):
            out.append((f.t_ns, got))
    return out
