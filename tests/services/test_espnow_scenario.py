"""The scenario timeline's ``espnow`` and ``serial`` kinds: parsed into messages, range-checked,
and turned into the exact frames protocol-ws.md section 6 gives."""

from __future__ import annotations

import struct

import pytest

from robot.espnow_dongle import Dongle
from services.net.espnow_protocol import AUTH, HEADER, MAGIC, VERSION, MsgType, decode_frame
from world.scenario import EspNowMessage, ScenarioError, SerialCommand, parse_scenario

HEAD = 'name = "e"\nduration_ms = 1000\n'


def entry(body: str) -> str:
    return HEAD + "[[timeline]]\nt_ms = 10\ncmd = \"espnow\"\n" + body


def test_parses_each_message_and_its_arguments() -> None:
    sc = parse_scenario(HEAD + """
[[timeline]]
t_ms = 1
cmd = "serial"
text = "espnow_init"
[[timeline]]
t_ms = 2
cmd = "espnow"
msg = "claim"
mac = "02:b0:66:00:00:b2"
[[timeline]]
t_ms = 3
cmd = "espnow"
msg = "command"
sub = "drive"
dir = "TurnL"
speed = 0.4
[[timeline]]
t_ms = 4
cmd = "espnow"
msg = "command"
sub = "servo"
servo = 1
angle = 200.0
[[timeline]]
t_ms = 5
cmd = "espnow"
msg = "command"
sub = "read"
sensor = "pose"
pairing_key = "00112233445566ff"
""")
    cmds = [e.command for e in sc.timeline]
    assert cmds[0] == SerialCommand("espnow_init")
    assert cmds[1] == EspNowMessage("claim", mac="02b0660000b2")
    assert cmds[2] == EspNowMessage("command", "drive", (5, 0.4))
    assert cmds[3] == EspNowMessage("command", "servo", (1, 200.0))
    assert cmds[4] == EspNowMessage("command", "read", (3,), pairing_key="00112233445566ff")


@pytest.mark.parametrize("body, key, problem", [
    ("", "timeline[0].msg", "required for cmd 'espnow'"),
    ('msg = "claim"\nsub = "stop"\n', "timeline[0].sub", "only by 'command'"),
    ('msg = "command"\n', "timeline[0].sub", "required for msg 'command'"),
    ('msg = "command"\nsub = "stop"\nlong = 0.5\n', "timeline[0].long", "not used by msg"),
    ('msg = "command"\nsub = "drive"\n', "timeline[0].dir", "required for sub 'drive'"),
    ('msg = "command"\nsub = "read"\n', "timeline[0].sensor", "required for sub 'read'"),
    ('msg = "command"\nsub = "led"\nr = 256\n', "timeline[0].r", "must be in [0, 255]"),
    ('msg = "command"\nsub = "buzzer"\nfreq_hz = -1\n', "timeline[0].freq_hz",
     "must be in [0, 65535]"),
    ('msg = "probe"\nmac = "02b066"\n', "timeline[0].mac", "12 hex digits"),
    ('msg = "probe"\ndevice_id = "00112233zz556677"\n', "timeline[0].device_id",
     "16 hex digits"),
    ('msg = "ping"\n', "timeline[0].msg", "must be one of"),
    ('msg = "probe"\ntext = "x"\n', "timeline[0].text", "not used by cmd 'espnow'"),
])
def test_bad_entries_name_the_key(body: str, key: str, problem: str) -> None:
    with pytest.raises(ScenarioError) as e:
        parse_scenario(entry(body))
    assert e.value.key == key and problem in str(e.value)


def test_espnow_keys_are_refused_by_other_kinds() -> None:
    with pytest.raises(ScenarioError, match="not used by cmd 'vector'"):
        parse_scenario(HEAD + '[[timeline]]\nt_ms = 1\ncmd = "vector"\nmsg = "probe"\n')


class _Cfg:
    class system:
        device_id = "0011223344556677"
        pairing_key = "8899aabbccddeeff"

    runtime_cfg = None


class _Fw:
    runtime_cfg = _Cfg


class _Air:
    listeners: list = []


def test_dongle_frames_have_the_documented_layout() -> None:
    d = Dongle(_Air(), lambda: _Fw())  # type: ignore[arg-type]
    probe = d.frame(EspNowMessage("probe"))
    assert probe == HEADER.pack(MAGIC, VERSION, MsgType.PROBE, bytes.fromhex("0011223344556677"))
    drive = d.frame(EspNowMessage("command", "drive_vec", (0.5, 0.0, -0.25)))
    assert drive[:11] == HEADER.pack(MAGIC, VERSION, MsgType.COMMAND,
                                     bytes.fromhex("0011223344556677"))
    assert drive[11:23] == AUTH.pack(bytes.fromhex("8899aabbccddeeff"), 0)
    assert drive[23:] == bytes([0x02]) + struct.pack("<fff", 0.5, 0.0, -0.25)
    claim = decode_frame(d.frame(EspNowMessage("claim")), bytes.fromhex("0011223344556677"))
    assert claim.type == MsgType.CLAIM and claim.session_token == 0 and len(claim.payload) == 8
    bad = d.frame(EspNowMessage("heartbeat", pairing_key="0000000000000000"))
    assert bad[11:19] == bytes(8)
