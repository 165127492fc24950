"""ConfigService over the emulated LittleFS: boot, defaults, fixtures, save, reload, round trip."""

from __future__ import annotations

import math
import shutil
from dataclasses import fields
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import services.config
from services.config.app_config import (
    ARENA,
    MOTION,
    SECTIONS,
    SYSTEM,
    WIFI,
    AppConfig,
    MotionRuntimeConfig,
    SystemRuntimeConfig,
    WifiRuntimeConfig,
)
from services.config.c_numbers import f32
from services.config.config_service import ConfigService, format_section
from services.config.littlefs import FsFault, FsFaults, LittleFS

#: the robot's shipped config files (a copy of the fixtures, installed with the package)
FIXTURES = Path(services.config.__file__).parent / "shipped"


def make(tmp_path: Path, files: dict[str, bytes] | None = None, faults: FsFaults | None = None,
         seed_fixtures: bool = False) -> tuple[ConfigService, LittleFS, list[str]]:
    root = tmp_path / "robot"
    (root / "config").mkdir(parents=True)
    if seed_fixtures:
        for f in FIXTURES.glob("*.cfg"):
            shutil.copyfile(f, root / "config" / f.name)
    for name, data in (files or {}).items():
        (root / "config" / name).write_bytes(data)
    fs = LittleFS(root, faults=faults)
    log: list[str] = []
    return ConfigService(fs, log=log.append), fs, log


def test_fresh_fs_gets_default_files_in_firmware_order(tmp_path):
    svc, fs, log = make(tmp_path)
    cfg, loaded = svc.boot_load()
    assert loaded and cfg == AppConfig()
    # the firmware prints nothing for the default files it writes (serial-log.md, boot line 7)
    assert log == [f"[CONFIG] Loading {p}" for p in ("/config/wifi.cfg", "/config/motion.cfg",
                   "/config/system.cfg", "/config/arena.cfg")] + [
        "[CONFIG] wifi=1 motion=1 system=1 arena=1"]
    defaults = AppConfig()
    for s in SECTIONS:
        assert fs.read_bytes(s.path) == format_section(s, getattr(defaults, s.attr))
    assert svc.warnings == []


def test_shipped_fixtures_parse_to_expected_structs(tmp_path):
    svc, fs, log = make(tmp_path, seed_fixtures=True)
    cfg, loaded = svc.boot_load()
    assert loaded
    assert cfg.wifi == WifiRuntimeConfig(wifi_sleep=False)
    assert cfg.motion == MotionRuntimeConfig()
    assert cfg.system == SystemRuntimeConfig(serial_baud=115200)
    assert log[-1] == "[CONFIG] wifi=1 motion=1 system=1 arena=1" and len(log) == 5
    assert svc.warnings == []
    for name in ("wifi.cfg", "motion.cfg", "system.cfg"):  # existing files are never touched
        assert fs.read_bytes(f"/config/{name}") == (FIXTURES / name).read_bytes()


def test_motion_fixture_is_exactly_the_written_default_format():
    assert (FIXTURES / "motion.cfg").read_bytes() == format_section(MOTION, MotionRuntimeConfig())
    wifi = format_section(WIFI, WifiRuntimeConfig(wifi_sleep=False))
    assert (FIXTURES / "wifi.cfg").read_bytes() == wifi


def test_missing_files_keep_defaults_and_arena_alone_is_not_loaded(tmp_path):
    unwritable = {"/config/wifi.cfg", "/config/motion.cfg", "/config/system.cfg"}
    svc, fs, log = make(tmp_path, files={"arena.cfg": b"width_mm=1\n"},
                        faults=FsFaults(fail_open_write=unwritable))
    cfg, loaded = svc.boot_load()
    assert loaded is False  # arena alone does not count as "loaded"
    assert cfg.arena.width_mm == 1.0 and cfg.wifi == WifiRuntimeConfig()
    assert log[:3] == [f"[CONFIG] Failed to open /config/{n}.cfg for write"
                       for n in ("wifi", "motion", "system")]
    assert log[3:] == ["[CONFIG] Missing file: /config/wifi.cfg",
                       "[CONFIG] Missing file: /config/motion.cfg",
                       "[CONFIG] Missing file: /config/system.cfg",
                       "[CONFIG] Loading /config/arena.cfg",
                       "[CONFIG] wifi=0 motion=0 system=0 arena=1"]
    assert "[Config] /config/wifi.cfg missing, could not be written" in svc.warnings


def test_empty_ssid_forces_station_off(tmp_path):
    svc, _, _ = make(tmp_path, files={"wifi.cfg": b"sta_enabled=1\nsta_ssid=\n"})
    cfg, _ = svc.boot_load()
    assert cfg.wifi.sta_enabled is False
    svc, _, _ = make(tmp_path / "b", files={"wifi.cfg": b"sta_enabled=1\nsta_ssid=home\n"})
    cfg, _ = svc.boot_load()
    assert cfg.wifi.sta_enabled is True


def test_corrupt_partition_is_formatted_and_defaults_written(tmp_path):
    faults = FsFaults(partition=FsFault.CORRUPT)
    svc, fs, log = make(tmp_path, files={"motion.cfg": b"slew_rate=9\n", "extra.bin": b"x"},
                        faults=faults)
    cfg, loaded = svc.boot_load()
    assert loaded and cfg.motion.slew_rate == 2.0
    assert log[0] == "[CONFIG] Loading /config/wifi.cfg"  # the firmware says nothing of it
    assert svc.warnings[0] == ("[Config] LittleFS mount failed: partition formatted (all files "
                               "erased)")
    assert not fs.exists("/config/extra.bin") and fs.exists("/config/arena.cfg")


def test_unavailable_fs_gives_defaults_not_loaded(tmp_path):
    svc, _, log = make(tmp_path, faults=FsFaults(partition=FsFault.NO_PARTITION))
    cfg, loaded = svc.boot_load()
    assert (cfg, loaded) == (AppConfig(), False)
    assert log == ["[CONFIG] LittleFS mount failed",
                   "[CONFIG] LittleFS unavailable, using defaults"]
    assert svc.save_all(cfg) is False
    assert log[-1] == "[CONFIG] LittleFS mount failed"  # saveAll tries to mount again


def test_reload_parses_into_current_values_and_creates_nothing(tmp_path):
    svc, fs, log = make(tmp_path, seed_fixtures=True)
    cfg, _ = svc.boot_load()
    cfg.motion.slew_rate = f32(7.0)
    cfg.arena.width_mm = f32(999.0)
    fs.host_path("/config/motion.cfg").write_bytes(b"heading_kp=0.5\n")
    fs.remove("/config/arena.cfg")
    log.clear()
    assert svc.reload(cfg)
    assert cfg.motion.heading_kp == f32(0.5) and cfg.motion.slew_rate == f32(7.0)
    assert cfg.arena.width_mm == f32(999.0)
    assert not fs.exists("/config/arena.cfg")
    assert log == ["[CONFIG] Loading /config/wifi.cfg", "[CONFIG] Loading /config/motion.cfg",
                   "[CONFIG] Loading /config/system.cfg",
                   "[CONFIG] Missing file: /config/arena.cfg",
                   "[CONFIG] wifi=1 motion=1 system=1 arena=0"]


def test_save_all_writes_four_files_in_order(tmp_path):
    svc, fs, _ = make(tmp_path)
    cfg, _ = svc.boot_load()
    cfg.wifi.hostname = "robo"
    order: list[str] = []
    real_open = fs.open
    fs.open = lambda p, m="r": (order.append(p) if m == "w" else None) or real_open(p, m)
    assert svc.save_all(cfg)
    assert order == [s.path for s in SECTIONS]
    assert b"hostname=robo\n" in fs.read_bytes("/config/wifi.cfg")


def test_save_all_stops_at_first_failure(tmp_path):
    svc, fs, log = make(tmp_path, seed_fixtures=True)
    cfg, _ = svc.boot_load()
    old_system = fs.read_bytes("/config/system.cfg")
    fs.faults.fail_open_write.add("/config/motion.cfg")
    cfg.wifi.hostname = "new"
    cfg.system.boot_delay_ms = 1
    assert svc.save_all(cfg) is False
    assert b"hostname=new" in fs.read_bytes("/config/wifi.cfg")
    assert fs.read_bytes("/config/system.cfg") == old_system
    assert log[-1] == "[CONFIG] Failed to open /config/motion.cfg for write"  # no "Saved" line
    assert svc.warnings[-1] == ("[Config] saveAll: cannot write /config/motion.cfg; stopped "
                                "(later files keep their old content)")


def test_power_cut_mid_write_leaves_partial_file_and_defaults(tmp_path):
    svc, fs, _ = make(tmp_path)
    cfg, _ = svc.boot_load()
    cfg.system.boot_delay_ms = 5
    cfg.system.telemetry_rate_hz = 9
    fs.faults.cut_write_after["/config/system.cfg"] = 40  # title + boot_delay_ms line survive
    assert svc.save_all(cfg) is False
    fs.faults.cut_write_after.clear()
    svc2 = ConfigService(LittleFS(fs.root), log=lambda _: None)
    cfg2, _ = svc2.boot_load()
    assert cfg2.system.boot_delay_ms == 5 and cfg2.system.telemetry_rate_hz == 5


def _full_custom() -> AppConfig:
    c = AppConfig()
    c.wifi = WifiRuntimeConfig(True, "home net", "p@ss=word", False, "ap", "longpassword",
                               "bot-1", False, 1234, False)
    c.motion = MotionRuntimeConfig(False, f32(0.75), f32(0.5), f32(0.125), 100, 0, False,
                                   f32(0.015625), f32(0.25), f32(0.03125), False, f32(4.5))
    c.system = SystemRuntimeConfig(10, 115200, False, True, 20, 30, False, False, False, False,
                                   5000, 50, True, 6, "0011223344556677", "8899AABBCCDDEEFF")
    c.arena.width_mm, c.arena.height_mm = f32(600.5), f32(400.0)
    c.arena.tag_center_from_corner_mm, c.arena.tag_size_mm = f32(30.0), f32(45.5)
    return c


def test_round_trip_keeps_every_key(tmp_path):
    svc, fs, _ = make(tmp_path)
    svc.boot_load()
    cfg = _full_custom()
    assert svc.save_all(cfg)
    loaded = AppConfig()
    assert svc.load(loaded) and loaded == cfg and svc.warnings == []


def test_round_trip_drops_only_what_the_firmware_drops(tmp_path):
    text = (b"# my notes\n; more\n\nhostname=a\nhostname=b\nunknown_key=1\nap_ssid = spaced \r\n"
            b"mdns_enabled=maybe\n")
    motion = b"input_deadband=0.0004\nheading_kp=0.1234567\n"
    svc, fs, _ = make(tmp_path, files={"wifi.cfg": text, "motion.cfg": motion})
    cfg, _ = svc.boot_load()
    assert svc.save_all(cfg)
    again = AppConfig()
    svc.load(again)
    assert (again.wifi, again.system, again.arena) == (cfg.wifi, cfg.system, cfg.arena)
    assert again.wifi.hostname == "b" and again.wifi.ap_ssid == "spaced"
    assert again.wifi.mdns_enabled is True  # a bad bool left the default, which is what's saved
    out = fs.read_bytes("/config/wifi.cfg")
    assert b"notes" not in out and b"unknown_key" not in out and b"hostname=b\n" in out
    assert b"ap_ssid=spaced\n" in out
    assert again.motion.input_deadband == 0.0  # 3 decimals: 0.0004 -> 0.000
    assert again.motion.heading_kp == f32(0.123457)  # 6 decimals


def _written_back(section, values):
    from services.config.config_service import parse_config_bytes

    target = type(values)()
    parse_config_bytes(format_section(section, values), section, target)
    return target


safe_text = st.text(st.characters(blacklist_characters="\n\r\t\x0b\x0c \x00",
                                  blacklist_categories=("Cs",)), max_size=20)


@settings(max_examples=60, deadline=None)
@given(ssid=safe_text, password=safe_text, timeout=st.integers(0, 2**32 - 1),
       sleep=st.booleans())
def test_round_trip_wifi_property(ssid, password, timeout, sleep):
    w = WifiRuntimeConfig(sta_ssid=ssid, sta_password=password, connect_timeout_ms=timeout,
                          wifi_sleep=sleep)
    back = _written_back(WIFI, w)
    # uint32 is written unsigned but re-read with atol, which clamps at 2147483647
    assert back.connect_timeout_ms == min(timeout, 2147483647)
    back.connect_timeout_ms = timeout
    assert back == w


def test_wrapped_uint32_does_not_survive_a_round_trip(tmp_path):
    svc, fs, _ = make(tmp_path, files={"system.cfg": b"boot_delay_ms=-1\n"})
    cfg, _ = svc.boot_load()
    assert cfg.system.boot_delay_ms == 4294967295
    svc.save_all(cfg)
    assert b"boot_delay_ms=4294967295\n" in fs.read_bytes("/config/system.cfg")
    again = AppConfig()
    svc.load(again)
    assert again.system.boot_delay_ms == 2147483647


@settings(max_examples=60, deadline=None)
@given(st.floats(width=32, allow_nan=False, allow_infinity=False, min_value=-1e6, max_value=1e6))
def test_round_trip_floats_round_to_written_decimals(x):
    x = f32(x)
    for section, cls, name in ((MOTION, MotionRuntimeConfig, "slew_rate"),
                               (MOTION, MotionRuntimeConfig, "heading_kd"),
                               (ARENA, type(AppConfig().arena), "width_mm")):
        spec = section.key(name)
        back = getattr(_written_back(section, cls(**{name: x})), name)
        assert back == f32(float(f"{x:.{spec.decimals}f}"))


def test_every_struct_field_has_a_key_and_back():
    for section in SECTIONS:
        names = [f.name for f in fields(type(getattr(AppConfig(), section.attr)))]
        assert names == [k.field for k in section.keys]
        assert all(k.default == getattr(getattr(AppConfig(), section.attr), k.field)
                   for k in section.keys)
    assert SYSTEM.key("pairing_key").serial_settable is False


def test_inf_and_nan_survive_a_round_trip():
    m = _written_back(MOTION, MotionRuntimeConfig(max_linear_speed=math.inf,
                                                  slew_rate=math.nan))
    assert m.max_linear_speed == math.inf and math.isnan(m.slew_rate)


@pytest.mark.parametrize("path", ["../x", "/../../etc/passwd", "config/../../y"])
def test_littlefs_paths_stay_inside_root(tmp_path, path):
    fs = LittleFS(tmp_path / "r")
    fs.begin()
    assert fs.host_path(path).resolve().is_relative_to((tmp_path / "r").resolve())


def test_flash_config_image_replaces_config_dir(tmp_path):
    fs = LittleFS(tmp_path / "robot")
    (tmp_path / "robot" / "config").mkdir(parents=True)
    (tmp_path / "robot" / "config" / "arena.cfg").write_bytes(b"width_mm=1\n")
    assert fs.flash_config_image(FIXTURES) == ["/config/motion.cfg", "/config/system.cfg",
                                               "/config/wifi.cfg"]
    svc = ConfigService(fs, log=lambda _: None)
    cfg, loaded = svc.boot_load()
    assert loaded and cfg.arena.width_mm == 555.0 and cfg.wifi.wifi_sleep is False
