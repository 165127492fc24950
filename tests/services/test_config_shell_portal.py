"""Serial-shell config commands, web-portal JSON/POST logic, kinematics.cfg (firmware-config.md)."""

from __future__ import annotations

import json
import random

import pytest

from services.config.app_config import AppConfig, consumer_hex_id
from services.config.c_numbers import f32
from services.config.config_portal_service import apply_post, config_json
from services.config.config_shell import (
    SerialLineReader,
    ShellCommandKind,
    apply_set,
    espnow_off,
    espnow_provision,
    format_config_list,
    parse_shell_line,
    provisioning_line,
)
from services.config.kinematics_cfg import format_kinematics, parse_kinematics
from services.core.kinematic_model import KinematicModel


def test_serial_reader_cr_ignored_lf_ends_line_and_256_cap():
    r = SerialLineReader()
    assert r.feed(b"li") == []
    assert r.feed(b"st\r\nsa") == ["list"]
    assert r.feed(b"ve\n") == ["save"]
    long = r.feed(b"x" * 300 + b"\n")
    assert long == ["x" * 256]


@pytest.mark.parametrize("line,kind", [
    ("list", ShellCommandKind.LIST), ("config", ShellCommandKind.LIST),
    ("cfg", ShellCommandKind.LIST), ("help", ShellCommandKind.HELP), ("?", ShellCommandKind.HELP),
    ("  save  ", ShellCommandKind.SAVE), ("reload", ShellCommandKind.RELOAD),
    ("espnow_init", ShellCommandKind.ESPNOW_INIT), ("flash", ShellCommandKind.FLASH),
    ("camera_on", ShellCommandKind.CAMERA_ON), ("temp", ShellCommandKind.TEMP),
    ("", ShellCommandKind.EMPTY), ("   ", ShellCommandKind.EMPTY),
    ("=5", ShellCommandKind.UNKNOWN), ("LIST", ShellCommandKind.UNKNOWN),
    ("hostname = bot ", ShellCommandKind.SET),
])
def test_shell_line_classification(line, kind):
    assert parse_shell_line(line).kind is kind


def test_shell_set_trims_and_converts():
    cmd = parse_shell_line(" slew_rate = 3.5x ")
    assert (cmd.key, cmd.value) == ("slew_rate", "3.5x")
    cfg = AppConfig()
    res = apply_set(cfg, cmd.key, cmd.value)
    assert res.ok and res.section == "motion" and cfg.motion.slew_rate == 3.5
    assert res.message == "Set motion.slew_rate=3.500 (trailing text 'x' ignored); saving"


def test_shell_set_unknown_and_pairing_key_refused():
    cfg = AppConfig()
    for key in ("nope", "pairing_key", "Hostname"):
        res = apply_set(cfg, key, "1")
        assert not res.ok and res.message.startswith(f"Unknown key: {key}")
    assert cfg == AppConfig()


def test_shell_set_bad_bool_keeps_value_but_is_known():
    cfg = AppConfig()
    res = apply_set(cfg, "field_centric", "maybe")
    assert res.ok and cfg.motion.field_centric is True


def test_list_shows_passwords_but_not_the_pairing_key():
    cfg = AppConfig()
    cfg.system.pairing_key = "00112233AABBCCDD"
    lines = format_config_list(cfg)
    assert "[CFG] ap_password=bugbot123" in lines and "[CFG] pairing_key=(set, hidden)" in lines
    assert not any("00112233AABBCCDD" in x for x in lines)
    assert len(lines) == 47 and lines[0] == "[CFG] === wifi ===" and lines[-1].startswith(
        "[CFG] tag_size_mm=")
    assert "[CFG] max_linear_speed=1.000" in lines and "[CFG] heading_kp=0.010000" in lines
    assert "[CFG] sta_enabled=0" in lines and "[CFG] width_mm=555.0" in lines
    assert format_config_list(AppConfig())[41] == "[CFG] pairing_key=(unset)"


def test_espnow_provisioning():
    cfg = AppConfig()
    dev, key = espnow_provision(cfg, random.Random(1), enable=True)
    assert len(dev) == 16 and len(key) == 16 and cfg.system.espnow_enabled
    dev2, key2 = espnow_provision(cfg, random.Random(2), enable=False)
    assert dev2 == dev and key2 != key
    espnow_off(cfg)
    assert cfg.system.espnow_enabled is False
    line = provisioning_line(dev, key, bytes.fromhex("a0b1c2d3e4f5"), 1)
    assert line == f"ESPNOW_INIT id={dev} key={key} mac=a0b1c2d3e4f5 ch=1 fw=1"
    assert dev == dev.lower() and key == key.lower()


@pytest.mark.parametrize("text,expected", [
    ("0011223344556677", bytes.fromhex("0011223344556677")),
    ("aabbccddeeff0011ZZ", bytes.fromhex("aabbccddeeff0011")),
    ("zz11223344556677", bytes.fromhex("0011223344556677")),
    ("0011", bytes(8)),
])
def test_hex_id_parsing(text, expected):
    assert consumer_hex_id(text) == expected


def test_portal_json_shape_and_decimals():
    cfg = AppConfig()
    text = config_json(cfg, 1000, 200)
    obj = json.loads(text)
    assert list(obj) == ["wifi", "motion", "system", "arena", "storage"]
    assert obj["wifi"]["ap_password"] == "bugbot123" and obj["wifi"]["sta_enabled"] is False
    assert '"max_linear_speed":1.000' in text and '"heading_kp":0.010000' in text
    assert '"width_mm":555.0' in text
    assert "espnow_enabled" not in obj["system"] and "device_id" not in obj["system"]
    assert obj["storage"] == {"total_bytes": 1000, "used_bytes": 200}


def test_portal_post_absent_params():
    cur = AppConfig()
    cur.wifi.sta_enabled, cur.wifi.sta_ssid, cur.wifi.sta_password = True, "home", "pw"
    cur.wifi.wifi_sleep, cur.motion.field_centric, cur.motion.heading_hold_enabled = \
        True, False, False
    cur.system.device_id = "0011223344556677"
    new = apply_post(cur, {})
    assert (new.wifi.sta_enabled, new.wifi.sta_ssid, new.wifi.sta_password) == (False, "", "")
    assert new.wifi.ap_enabled and new.wifi.mdns_enabled and not new.wifi.wifi_sleep
    assert new.motion.field_centric is True and new.motion.heading_hold_enabled is False
    assert new.wifi.ap_ssid == "bugbot_setup" and new.system.device_id == "0011223344556677"
    assert cur.wifi.sta_ssid == "home"  # the running config is not modified


def test_portal_post_values_and_validation():
    params = {"sta_ssid": "net", "sta_enabled": " YES ", "ap_enabled": "0", "ap_ssid": "",
              "ap_password": "short", "hostname": "", "mdns_enabled": "nope",
              "slew_rate": "abc", "control_rate_hz": "25Hz", "arena_width_mm": "50",
              "arena_height_mm": "250", "arena_tag_size_mm": "40.25"}
    new = apply_post(AppConfig(), params)
    assert new.wifi.sta_enabled and new.wifi.sta_ssid == "net"
    assert new.wifi.ap_enabled is True  # always forced on
    assert new.wifi.ap_ssid == "bugbot_setup" and new.wifi.ap_password == "bugbot123"
    assert new.wifi.hostname == "bugbot" and new.wifi.mdns_enabled is False
    assert new.motion.slew_rate == 0.0 and new.motion.control_rate_hz == 25
    assert new.arena.width_mm == 100.0 and new.arena.height_mm == 250.0
    assert new.arena.tag_size_mm == 40.25


def test_kinematics_parser_rules():
    text = (b"# comment=5\nk_lin_fwd=123.4567\nk_lin_lat =9\n  k_rot=1.5\ncalibrated=0.0\n"
            b"junk\nother=1\n")
    m = parse_kinematics(text)
    assert m.k_lin_fwd_mm_s == f32(123.4567) and m.k_lin_lat_mm_s == 0.0  # key not trimmed
    assert m.k_rot_rad_s == 1.5 and m.calibrated is False
    assert parse_kinematics(b"calibrated=2\n").calibrated is True


def test_kinematics_written_format():
    m = KinematicModel(f32(250.12345), f32(-80.5), f32(3.14159265), False)
    assert format_kinematics(m) == (b"k_lin_fwd=250.123\nk_lin_lat=-80.500\nk_rot=3.141593\n"
                                    b"calibrated=1\n")
    back = parse_kinematics(format_kinematics(m))
    assert back.calibrated and back.k_lin_fwd_mm_s == f32(250.123)
