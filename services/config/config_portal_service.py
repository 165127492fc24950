"""ConfigPortalService (ConfigPortalService.cpp:67-297): the /config page and /api/config.

Pure functions: `config_json` renders the running config, `apply_post` builds the new config a
form POST would save. `ConfigPortalService` is the service setup() attaches to the web server
(main.cpp:690-691, Wi-Fi mode only: ESP-NOW mode starts no server): its handlers run in
``async_tcp`` (firmware-tasks.md section 5) and give (status, content type, body). A POST saves
all four files; on failure 500 text/plain and the running config unchanged; on success the
running config is replaced (a whole-struct assignment under no lock, H14; fix ``h14``: under
services/config/config_lock.py's mutex, with the serial shell), 200 JSON, and the
``cfg_reboot`` task (no affinity, priority 1, 2048 bytes, internal RAM; firmware-tasks.md
section 1 row 9) restarts the chip 1200 ms later, so the reply goes out first. Each handler's
CPU cost is charged in async_tcp (the page is a ~16 KB string, H22a): at priority 10 on core 1
it preempts odom, motion and a lidar task that holds g_i2cMutex. Fix ``h22``: each handler's work
(page, JSON, the POST's edit and save) runs in a one-shot ``portal_job`` task (priority 1, core 1)
while async_tcp waits, blocked, for it and then answers. The page's HTML is the emulator's own
(robot/http_routes.py), the firmware's is not in the spec.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from typing import Any

from services.config.app_config import ARENA, MOTION, SYSTEM, WIFI, AppConfig, KeySpec, ValueType
from services.config.c_numbers import ascii_lower, c_trim
from services.config.config_lock import NO_LOCK
from services.config.config_values import TRUE_WORDS, convert, format_value
from services.config.littlefs import LittleFS
from services.costs import Cost
from services.fixes import FAITHFUL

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


SAVE_FAILED_TEXT = "save failed"  # the 500 body's text is not in the spec: an emulator choice
CFG_REBOOT_STACK = 2048
CFG_REBOOT_PRIO = 1
PORTAL_JOB_STACK, PORTAL_JOB_PRIO, PORTAL_JOB_CORE = 8192, 1, 1  # fix h22 (loopTask's peer)

COSTS: dict[str, Cost] = {
    "portal.page": Cost(700.0, 80, "the /config page: a ~16 KB Arduino String built by "
                        "concatenation (H22a: 'portal page ~16 KB string')"),
    "portal.get": Cost(150.0, 20, "the /api/config JSON: ~45 values formatted into a String"),
    "portal.post": Cost(120.0, 15, "the POST: ~45 getParam lookups, conversions and the "
                        "validation rules"),
}
"""CPU cost of each portal handler in async_tcp (estimates at 240 MHz)."""

Reply = tuple[int, str, str]


def _cost(name: str) -> None:
    from emu.freertos import cpu_us
    c = COSTS[name]
    cpu_us(c.us, c.jitter_us)


def _cfg_reboot(_arg: Any) -> None:
    """The cfg_reboot task (ConfigPortalService.cpp:216): 1.2 s, then restart the chip."""
    from emu.freertos import esp_restart, pdMS_TO_TICKS, vTaskDelay, vTaskDelete
    vTaskDelay(pdMS_TO_TICKS(REBOOT_DELAY_MS))
    esp_restart()
    vTaskDelete(None)


class ConfigPortalService:
    """The portal of one boot: attached to the web server in Wi-Fi mode, else inert."""

    def __init__(self, fw: Any) -> None:
        self.fw = fw  # services.main.Firmware: runtime_cfg, cfg_svc, fs
        self.attached_ = False
        self.saves = 0

    def attach(self, ws: Any) -> None:
        """Register the /config and /api/config routes on the (not yet started) server."""
        self.attached_ = True

    def attached(self) -> bool:
        """The routes are registered (setup's Wi-Fi branch ran step 1)."""
        return self.attached_

    def _run(self, work: Callable[[], Reply]) -> Reply:
        """The handler's work, in async_tcp; with fix h22 in a one-shot priority-1 task on
        core 1 while async_tcp waits for it blocked (so it preempts no control task)."""
        from emu.freertos import (
            portMAX_DELAY,
            vSemaphoreDelete,
            vTaskDelete,
            xSemaphoreCreateBinary,
            xSemaphoreGive,
            xSemaphoreTake,
            xTaskCreatePinnedToCore,
        )
        if not getattr(self.fw, "fixes", FAITHFUL).h22:
            return work()
        done = xSemaphoreCreateBinary()
        out: list[Reply] = []

        def job(_arg: Any) -> None:
            out.append(work())
            xSemaphoreGive(done)
            vTaskDelete(None)
        xTaskCreatePinnedToCore(job, "portal_job", PORTAL_JOB_STACK, None, PORTAL_JOB_PRIO,
                                None, PORTAL_JOB_CORE)
        xSemaphoreTake(done, portMAX_DELAY)
        vSemaphoreDelete(done)
        return out[0]

    def handle_page(self, html: str) -> Reply:
        """GET /config (and /config/...): the settings form."""
        return self._run(lambda: self._page(html))

    def handle_get(self) -> Reply:
        """GET /api/config: the running config as JSON, passwords in clear, FS figures."""
        return self._run(self._get)

    def handle_post(self, params: Mapping[str, str]) -> Reply:
        """POST /api/config: validate, save all four files, reply, reboot 1.2 s later."""
        return self._run(lambda: self._post(params))

    def _page(self, html: str) -> Reply:
        _cost("portal.page")
        return 200, "text/html", html

    def _get(self) -> Reply:
        _cost("portal.get")
        fw = self.fw
        return 200, "application/json", config_json_for_fs(fw.runtime_cfg, fw.fs)

    def _post(self, params: Mapping[str, str]) -> Reply:
        from emu.freertos import xTaskCreate
        _cost("portal.post")
        fw = self.fw
        with getattr(fw, "cfg_lock", NO_LOCK):  # fix h14: copy, save, assign under the mutex
            new = apply_post(fw.runtime_cfg, params)
            if not fw.cfg_svc.save_all(new):
                return 500, "text/plain", SAVE_FAILED_TEXT
            fw.runtime_cfg = new
        self.saves += 1
        xTaskCreate(_cfg_reboot, "cfg_reboot", CFG_REBOOT_STACK, None, CFG_REBOOT_PRIO, None)
        return 200, "application/json", POST_OK_JSON
