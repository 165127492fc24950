"""ConfigService parser rules on bad input (firmware-config.md section 2), with exact warnings."""

from __future__ import annotations

import math

import pytest

from services.config.app_config import MOTION, SYSTEM, WIFI, AppConfig
from services.config.c_numbers import f32
from services.config.config_service import parse_config_bytes


def parse(section, text: bytes | str, cfg: AppConfig | None = None):
    cfg = cfg or AppConfig()
    data = text.encode() if isinstance(text, str) else text
    target = getattr(cfg, section.attr)
    return target, parse_config_bytes(data, section, target)


@pytest.mark.parametrize("bom", [b"\xff\xfe", b"\xfe\xff"])
def test_utf16_bom_rejects_whole_file(bom):
    wifi, rep = parse(WIFI, bom + "hostname=x\n".encode("utf-16-le"))
    assert wifi.hostname == "bugbot" and not rep.parsed and rep.applied == []
    assert rep.warnings == ["[Config] /config/wifi.cfg: starts with a UTF-16 byte order mark, "
                            "whole file ignored (save as UTF-8)"]
    _, rep = parse(WIFI, bom + b"hostname=x\n")  # even if the rest were readable
    assert not rep.parsed


def test_utf8_bom_glued_to_comment_makes_it_malformed():
    _, rep = parse(WIFI, b"\xef\xbb\xbf# Wi-Fi configuration\nhostname=h\n")
    assert rep.warnings == ["[Config] /config/wifi.cfg:1: malformed line (no '='), ignored: "
                            "'\\ufeff# Wi-Fi configuration' (a UTF-8 byte order mark is glued "
                            "to this line)"]
    assert rep.applied == [("hostname", "h")]


def test_utf8_bom_glued_to_key_makes_it_unknown():
    wifi, rep = parse(WIFI, b"\xef\xbb\xbfhostname=h\n")
    assert wifi.hostname == "bugbot"
    assert rep.warnings == ["[Config] /config/wifi.cfg:1: unknown key '\\ufeffhostname' for "
                            "section wifi, ignored (a UTF-8 byte order mark is glued to this line)"]


def test_crlf_whitespace_and_last_line_without_lf():
    text = b"  hostname \t=\t robo \r\n\x0bap_ssid=net\x0c\r\nmdns_enabled=0"
    wifi, rep = parse(WIFI, text)
    assert (wifi.hostname, wifi.ap_ssid, wifi.mdns_enabled) == ("robo", "net", False)
    assert rep.warnings == []


def test_blank_lines_and_comments_are_silent():
    text = "\n   \n\t\r\n# c=1\n  ; hostname=x\n// hostname=y\nhostname=z\n"
    wifi, rep = parse(WIFI, text)
    assert wifi.hostname == "z" and rep.warnings == []


def test_no_inline_comments():
    wifi, rep = parse(WIFI, "hostname=bot # mine\n")
    assert wifi.hostname == "bot # mine" and rep.warnings == []
    motion, rep = parse(MOTION, "control_rate_hz=25 # Hz\n")
    assert motion.control_rate_hz == 25
    assert rep.warnings == ["[Config] /config/motion.cfg:1: control_rate_hz='25 # Hz': trailing "
                            "text ' # Hz' ignored, applied as 25"]


def test_line_without_equals_is_malformed():
    _, rep = parse(WIFI, "hostname\n")
    assert rep.warnings == ["[Config] /config/wifi.cfg:1: malformed line (no '='), ignored: "
                            "'hostname'"]


def test_empty_key_skipped():
    wifi, rep = parse(WIFI, "  = bugbot2\n")
    assert wifi.hostname == "bugbot"
    assert rep.warnings == ["[Config] /config/wifi.cfg:1: empty key, ignored: '= bugbot2'"]


def test_keys_are_case_sensitive_and_unknown_keys_logged_with_section():
    wifi, rep = parse(WIFI, "Hostname=x\nslew_rate=3\n")
    assert wifi.hostname == "bugbot"
    assert rep.warnings == [
        "[Config] /config/wifi.cfg:1: unknown key 'Hostname' for section wifi, ignored",
        "[Config] /config/wifi.cfg:2: unknown key 'slew_rate' for section wifi, ignored",
    ]


def test_value_split_at_first_equals_and_may_be_empty():
    wifi, rep = parse(WIFI, "ap_password=a=b==c\nsta_ssid=\n", )
    assert wifi.ap_password == "a=b==c" and wifi.sta_ssid == ""
    assert rep.warnings == []


def test_duplicate_key_last_wins():
    wifi, rep = parse(WIFI, "hostname=a\nhostname=b\n")
    assert wifi.hostname == "b"
    assert rep.warnings == ["[Config] /config/wifi.cfg:2: duplicate key 'hostname' (also on "
                            "line 1); the last one wins"]


@pytest.mark.parametrize("word,value", [
    ("1", True), ("true", True), ("TRUE", True), ("Yes", True), ("oN", True),
    ("0", False), ("false", False), ("No", False), ("OFF", False),
])
def test_bool_words(word, value):
    system, rep = parse(SYSTEM, f"log_to_sd={word}\n")
    assert system.log_to_sd is value and rep.warnings == []
    system, _ = parse(SYSTEM, f"midi_enabled={word}\n")
    assert system.midi_enabled is value


@pytest.mark.parametrize("word", ["", "2", "yes!", "t", "enabled", "1.0"])
def test_bad_bool_keeps_previous_value(word):
    cfg = AppConfig()
    cfg.system.log_to_sd = True
    system, rep = parse(SYSTEM, f"log_to_sd={word}\n", cfg)
    assert system.log_to_sd is True
    assert rep.warnings == [f"[Config] /config/system.cfg:1: log_to_sd={word!r}: not a bool "
                            "(1/true/yes/on, 0/false/no/off), value unchanged"]


@pytest.mark.parametrize("text,value,notes", [
    ("300", 300, None),
    ("+7", 7, None),
    ("12ab", 12, "trailing text 'ab' ignored"),
    ("abc", 0, "not a number"),
    ("", 0, "empty value"),
    ("- 5", 0, "not a number"),
    ("-1", 4294967295, "negative, wraps as uint32"),
    ("99999999999", 2147483647, "outside the int32 range, clamped"),
    ("-99999999999", 2147483648, "outside the int32 range, clamped; negative, wraps as uint32"),
    ("0x10", 0, "trailing text 'x10' ignored"),
    ("1e3", 1, "trailing text 'e3' ignored"),
])
def test_uint32_atol_semantics(text, value, notes):
    system, rep = parse(SYSTEM, f"boot_delay_ms={text}\n")
    assert system.boot_delay_ms == value
    expected = [] if notes is None else [
        f"[Config] /config/system.cfg:1: boot_delay_ms={text!r}: {notes}, applied as {value}"]
    assert rep.warnings == expected


@pytest.mark.parametrize("text,value", [("6", 6), ("257", 1), ("-1", 255), ("0", 0)])
def test_uint8_keeps_low_bits(text, value):
    system, _ = parse(SYSTEM, f"espnow_channel={text}\n")
    assert system.espnow_channel == value


@pytest.mark.parametrize("text,value,warned", [
    ("2.5", 2.5, False),
    ("1,5", 1.0, True),
    ("junk", 0.0, True),
    ("", 0.0, True),
    (".5e1", 5.0, False),
    ("-3", -3.0, False),
    ("0.1", f32(0.1), False),
    ("inf", math.inf, False),
    ("-Infinity", -math.inf, False),
    ("1e39", math.inf, True),
])
def test_float_atof_semantics(text, value, warned):
    motion, rep = parse(MOTION, f"slew_rate={text}\n")
    assert motion.slew_rate == value
    assert bool(rep.warnings) is warned


def test_float_nan_accepted():
    motion, rep = parse(MOTION, "max_linear_speed=nan\n")
    assert math.isnan(motion.max_linear_speed) and rep.warnings == []


def test_exact_float_warning():
    _, rep = parse(MOTION, "slew_rate=1,5\n")
    assert rep.warnings == ["[Config] /config/motion.cfg:1: slew_rate='1,5': trailing text ',5' "
                            "ignored, applied as 1.000"]


def test_no_range_validation():
    motion, rep = parse(MOTION, "max_linear_speed=-5\ninput_deadband=7\n")
    assert motion.max_linear_speed == -5.0 and motion.input_deadband == 7.0
    assert rep.warnings == []


def test_strings_verbatim_with_quotes():
    wifi, _ = parse(WIFI, 'sta_ssid="my net"\n')
    assert wifi.sta_ssid == '"my net"'


def test_overlong_line_is_read_whole():
    ssid = "s" * 10_000
    wifi, rep = parse(WIFI, f"sta_ssid={ssid}\n")
    assert wifi.sta_ssid == ssid and rep.warnings == []


def test_non_utf8_bytes_kept():
    wifi, _ = parse(WIFI, b"sta_ssid=caf\xe9\xff\n")
    assert wifi.sta_ssid.encode("utf-8", "surrogateescape") == b"caf\xe9\xff"


def test_parse_into_current_values_without_reset():
    cfg = AppConfig()
    cfg.wifi.hostname = "kept"
    wifi, _ = parse(WIFI, "ap_ssid=x\n", cfg)
    assert wifi.hostname == "kept" and wifi.ap_ssid == "x"
