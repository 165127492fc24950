"""Config portal logic (ConfigPortalService.cpp:67-127, :233-297): GET /api/config JSON and POST.

Pure functions: `config_json` renders the running config, `apply_post` builds the new config a
form POST would save. Serving, saving all four files and the 1.2 s reboot stay with the caller.
"""

from __future__ import annotations

import json
from collections.abc import Mapping

from services.config.app_config import ARENA, MOTION, SYSTEM, WIFI, AppConfig, KeySpec, ValueType
from services.config.c_numbers import ascii_lower, c_trim
from services.config.config_values import TRUE_WORDS, convert, format_value
from services.config.littlefs import LittleFS

ESPNOW_KEYS = frozenset({"espnow_enabled", "espnow_channel", "device_id", "pairing_key"})
SYSTEM_PORTAL_KEYS = tuple(k for k in SYSTEM.keys if k.key not in ESPNOW_KEYS)
ARENA_PARAMS = {"arena_width_mm": "width_mm", "arena_height_mm": "height_mm",
                "arena_tag_center_mm": "tag_center_from_corner_mm",
                "arena_tag_size_mm": "tag_size_mm"}
ABSENT_BOOL = {"sta_enabled": False, "ap_enabled": True, "mdns_enabled": True,
               "wifi_sleep": False, "field_centric": True}
ABSENT_STRING_CLEARS = frozenset({"sta_ssid", "sta_password"})
POST_OK_JSON = '{"ok":true,"message":"saved","rebooting":true}'
REBOOT_DELAY_MS = 1200
MIN_ARENA_MM = 100.0


def _json_value(spec: KeySpec, value: object) -> str:
    if spec.type is ValueType.BOOL:
        return "true" if value else "false"
    if spec.type is ValueType.STR:
        return json.dumps(value)
    return format_value(spec, value)


def _json_object(keys: tuple[KeySpec, ...], values: object) -> str:
    items = (f'"{k.key}":{_json_value(k, getattr(values, k.field))}' for k in keys)
    return "{" + ",".join(items) + "}"


def config_json(cfg: AppConfig, total_bytes: int, used_bytes: int) -> str:
    """GET /api/config body: wifi, motion, system (no ESP-NOW keys), arena, storage."""
    parts = [
        f'"wifi":{_json_object(WIFI.keys, cfg.wifi)}',
        f'"motion":{_json_object(MOTION.keys, cfg.motion)}',
        f'"system":{_json_object(SYSTEM_PORTAL_KEYS, cfg.system)}',
        f'"arena":{_json_object(ARENA.keys, cfg.arena)}',
        f'"storage":{{"total_bytes":{total_bytes},"used_bytes":{used_bytes}}}',
    ]
    return "{" + ",".join(parts) + "}"


def config_json_for_fs(cfg: AppConfig, fs: LittleFS) -> str:
    """GET /api/config with the storage figures of `fs`."""
    return config_json(cfg, fs.total_bytes(), fs.used_bytes())


def _apply_param(values: object, spec: KeySpec, params: Mapping[str, str], name: str) -> None:
    present = name in params
    if spec.type is ValueType.BOOL:
        if present:
            setattr(values, spec.field, ascii_lower(c_trim(params[name])) in TRUE_WORDS)
        elif spec.key in ABSENT_BOOL:
            setattr(values, spec.field, ABSENT_BOOL[spec.key])
    elif spec.type is ValueType.STR:
        if present:
            setattr(values, spec.field, params[name])
        elif spec.key in ABSENT_STRING_CLEARS:
            setattr(values, spec.field, "")
    elif present:
        setattr(values, spec.field, convert(spec, c_trim(params[name])).value)


def apply_post(current: AppConfig, params: Mapping[str, str]) -> AppConfig:
    """POST /api/config: a new config from the current one, form fields and portal validation."""
    cfg = current.copy()
    for section, keys in ((WIFI, WIFI.keys), (MOTION, MOTION.keys), (SYSTEM, SYSTEM_PORTAL_KEYS)):
        values = getattr(cfg, section.attr)
        for spec in keys:
            _apply_param(values, spec, params, spec.key)
    for param, key in ARENA_PARAMS.items():
        spec = ARENA.key(key)
        assert spec is not None
        _apply_param(cfg.arena, spec, params, param)
    _validate(cfg)
    return cfg


def _validate(cfg: AppConfig) -> None:
    """Portal validation rules (ConfigPortalService.cpp:277-293)."""
    if cfg.arena.width_mm < MIN_ARENA_MM:
        cfg.arena.width_mm = MIN_ARENA_MM
    if cfg.arena.height_mm < MIN_ARENA_MM:
        cfg.arena.height_mm = MIN_ARENA_MM
    w = cfg.wifi
    if w.sta_ssid == "":
        w.sta_enabled = False
    if w.ap_ssid == "":
        w.ap_ssid = "bugbot_setup"
    w.ap_enabled = True
    if len(w.ap_password.encode("utf-8", "surrogateescape")) < 8:
        w.ap_password = "bugbot123"
    if w.hostname == "":
        w.hostname = "bugbot"
