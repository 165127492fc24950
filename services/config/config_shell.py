"""Serial-shell config commands (main.cpp:947-1071) as pure functions: line assembly, parse, apply.

The loop task feeds Serial bytes to `SerialLineReader`, classifies each line with
`parse_shell_line` and, for `key=value`, calls `apply_set`; saving, motion push and restarts stay
with the caller. The lines the shell prints are the firmware's (`SHELL_LINES`, `format_config_list`,
`help_lines`; serial-log.md "Serial config shell"); `SetResult.message` is an emulator-side note.
"""

from __future__ import annotations

import random
from dataclasses import dataclass
from enum import Enum

from services.config.app_config import AppConfig, find_key
from services.config.c_numbers import c_trim
from services.config.config_values import convert, format_value
from services.util.c_printf import c_format

MAX_LINE_CHARS = 256
PASSWORD_KEYS = frozenset({"sta_password", "ap_password"})
FW_VERSION = 1

SHELL_LINES: dict[str, str] = {
    "espnow_init_line": "ESPNOW_INIT id=%s key=%s mac=%s ch=%u fw=%u\n",
    "espnow_init_failed": "[CFG] espnow_init: save FAILED",
    "espnow_init_ok": "[CFG] espnow_init OK  -  rebooting into ESP-NOW mode",
    "regenerate_failed": "[CFG] regenerate_key: save FAILED",
    "regenerate_ok": "[CFG] regenerate_key OK (no reboot)",
    "espnow_off_failed": "[CFG] espnow_off: save FAILED",
    "espnow_off_ok": "[CFG] espnow_off OK  -  rebooting into WiFi mode",
    "flash": "[BugBot] entering download mode...",
    "camera_on": "[BugBot] camera resume requested",
    "camera_off": "[BugBot] camera suspend requested",
    "temp": "[TEMP] ESP32-S3 die: %.1f C\n",
    "saved": "[CFG] Saved OK",
    "save_failed": "[CFG] Save FAILED",
    "reloaded": "[CFG] Reloaded from flash",
    "unknown_command": "[CFG] Unknown command: %s  (type 'help')\n",
    "set_ok": "[CFG] OK: %s = %s  (saved)\n",
    "set_save_failed": "[CFG] Set OK but save FAILED: %s\n",
    "unknown_key": "[CFG] Unknown key: %s  (type 'help')\n",
}
"""The shell's own lines (main.cpp:939-1054), as printf formats."""

HELP_LINES: tuple[str, ...] = (
    "[CFG] Commands:",
    "[CFG]   list               -  print all current values",
    "[CFG]   save               -  write current config to flash",
    "[CFG]   reload             -  reload config from flash",
    "[CFG]   help               -  this message",
    "[CFG]   key=value          -  set a config key and save",
    "[CFG]   espnow_init        -  provision id+key, enable ESP-NOW, print ESPNOW_INIT, reboot",
    "[CFG]   regenerate_key     -  roll pairing_key only (re-bind host), print ESPNOW_INIT",
    "[CFG]   espnow_off         -  disable ESP-NOW, reboot into WiFi mode",
    "[CFG] Keys (wifi): sta_enabled sta_ssid sta_password ap_enabled ap_ssid",
    "[CFG]              ap_password hostname mdns_enabled connect_timeout_ms wifi_sleep",
    "[CFG] Keys (motion): field_centric max_linear_speed max_rot_speed input_deadband",
    "[CFG]               control_rate_hz teleop_timeout_ms heading_hold_enabled",
    "[CFG]               heading_kp heading_ki heading_kd slew_limit_enabled slew_rate",
    "[CFG] Keys (system): boot_delay_ms serial_baud safe_boot_on_config_error log_to_sd",
    "[CFG]               telemetry_rate_hz ui_update_rate_hz start_web_ui_on_boot",
    "[CFG]               midi_enabled udp_messages_enabled auto_peripheral_power",
    "[CFG]               peripheral_idle_timeout_ms peripheral_power_on_settle_ms",
    "[CFG] Keys (espnow): espnow_enabled espnow_channel device_id",
    "[CFG]               (pairing_key is set only via espnow_init / regenerate_key)",
    "[CFG] Keys (arena): width_mm height_mm tag_center_from_corner_mm tag_size_mm",
    "[CFG] Note: wifi/system/arena changes take effect on next reboot.",
    "[CFG]       motion changes apply immediately.",
)
"""The `help` block (main.cpp:897-919)."""

LIST_LINES: tuple[tuple[str, str | None, str], ...] = (
    ("[CFG] === wifi ===", None, ""),
    ("[CFG] sta_enabled=%s\n", "wifi", "sta_enabled"),
    ("[CFG] sta_ssid=%s\n", "wifi", "sta_ssid"),
    ("[CFG] sta_password=%s\n", "wifi", "sta_password"),
    ("[CFG] ap_enabled=%s\n", "wifi", "ap_enabled"),
    ("[CFG] ap_ssid=%s\n", "wifi", "ap_ssid"),
    ("[CFG] ap_password=%s\n", "wifi", "ap_password"),
    ("[CFG] hostname=%s\n", "wifi", "hostname"),
    ("[CFG] mdns_enabled=%s\n", "wifi", "mdns_enabled"),
    ("[CFG] connect_timeout_ms=%lu\n", "wifi", "connect_timeout_ms"),
    ("[CFG] wifi_sleep=%s\n", "wifi", "wifi_sleep"),
    ("[CFG] === motion ===", None, ""),
    ("[CFG] field_centric=%s\n", "motion", "field_centric"),
    ("[CFG] max_linear_speed=%.3f\n", "motion", "max_linear_speed"),
    ("[CFG] max_rot_speed=%.3f\n", "motion", "max_rot_speed"),
    ("[CFG] input_deadband=%.3f\n", "motion", "input_deadband"),
    ("[CFG] control_rate_hz=%lu\n", "motion", "control_rate_hz"),
    ("[CFG] teleop_timeout_ms=%lu\n", "motion", "teleop_timeout_ms"),
    ("[CFG] heading_hold_enabled=%s\n", "motion", "heading_hold_enabled"),
    ("[CFG] heading_kp=%.6f\n", "motion", "heading_kp"),
    ("[CFG] heading_ki=%.6f\n", "motion", "heading_ki"),
    ("[CFG] heading_kd=%.6f\n", "motion", "heading_kd"),
    ("[CFG] slew_limit_enabled=%s\n", "motion", "slew_limit_enabled"),
    ("[CFG] slew_rate=%.3f\n", "motion", "slew_rate"),
    ("[CFG] === system ===", None, ""),
    ("[CFG] boot_delay_ms=%lu\n", "system", "boot_delay_ms"),
    ("[CFG] serial_baud=%lu\n", "system", "serial_baud"),
    ("[CFG] safe_boot_on_config_error=%s\n", "system", "safe_boot_on_config_error"),
    ("[CFG] log_to_sd=%s\n", "system", "log_to_sd"),
    ("[CFG] telemetry_rate_hz=%lu\n", "system", "telemetry_rate_hz"),
    ("[CFG] ui_update_rate_hz=%lu\n", "system", "ui_update_rate_hz"),
    ("[CFG] start_web_ui_on_boot=%s\n", "system", "start_web_ui_on_boot"),
    ("[CFG] midi_enabled=%s\n", "system", "midi_enabled"),
    ("[CFG] udp_messages_enabled=%s\n", "system", "udp_messages_enabled"),
    ("[CFG] auto_peripheral_power=%s\n", "system", "auto_peripheral_power"),
    ("[CFG] peripheral_idle_timeout_ms=%lu\n", "system", "peripheral_idle_timeout_ms"),
    ("[CFG] peripheral_power_on_settle_ms=%lu\n", "system", "peripheral_power_on_settle_ms"),
    ("[CFG] === espnow ===", None, ""),
    ("[CFG] espnow_enabled=%s\n", "system", "espnow_enabled"),
    ("[CFG] espnow_channel=%u\n", "system", "espnow_channel"),
    ("[CFG] device_id=%s\n", "system", "device_id"),
    ("[CFG] pairing_key=%s\n", "system", "pairing_key"),
    ("[CFG] === arena ===", None, ""),
    ("[CFG] width_mm=%.1f\n", "arena", "width_mm"),
    ("[CFG] height_mm=%.1f\n", "arena", "height_mm"),
    ("[CFG] tag_center_from_corner_mm=%.1f\n", "arena", "tag_center_from_corner_mm"),
    ("[CFG] tag_size_mm=%.1f\n", "arena", "tag_size_mm"),
)
"""The `list` block (main.cpp:847-893): format, section attribute and field of each line."""


def shell_line(kind: str, *args: object) -> str:
    """One of the shell's lines, formatted (without its line ending)."""
    return c_format(SHELL_LINES[kind], *args).rstrip("\n")


class ShellCommandKind(Enum):
    """What a trimmed serial line asks for."""

    EMPTY = "empty"
    LIST = "list"
    HELP = "help"
    SAVE = "save"
    RELOAD = "reload"
    SET = "set"
    ESPNOW_INIT = "espnow_init"
    REGENERATE_KEY = "regenerate_key"
    ESPNOW_OFF = "espnow_off"
    FLASH = "flash"
    CAMERA_ON = "camera_on"
    CAMERA_OFF = "camera_off"
    TEMP = "temp"
    UNKNOWN = "unknown"


K = ShellCommandKind
COMMANDS: dict[str, ShellCommandKind] = {
    "list": K.LIST, "config": K.LIST, "cfg": K.LIST, "help": K.HELP, "?": K.HELP,
    "save": K.SAVE, "reload": K.RELOAD, "espnow_init": K.ESPNOW_INIT,
    "regenerate_key": K.REGENERATE_KEY, "espnow_off": K.ESPNOW_OFF, "flash": K.FLASH,
    "camera_on": K.CAMERA_ON, "camera_off": K.CAMERA_OFF, "temp": K.TEMP,
}
del K


class SerialLineReader:
    """Serial line assembly: CR ignored, LF ends a line, at most 256 chars kept per line."""

    def __init__(self) -> None:
        self._buf = bytearray()

    def feed(self, data: bytes) -> list[str]:
        """Consume pending bytes; return the completed lines (untrimmed)."""
        lines = []
        for byte in data:
            if byte == 0x0D:
                continue
            if byte == 0x0A:
                lines.append(self._buf.decode("utf-8", "surrogateescape"))
                self._buf.clear()
            elif len(self._buf) < MAX_LINE_CHARS:
                self._buf.append(byte)
        return lines


@dataclass(frozen=True)
class ShellCommand:
    """A classified serial line; `key`/`value` are set (trimmed) for SET."""

    kind: ShellCommandKind
    line: str = ""
    key: str | None = None
    value: str | None = None


def parse_shell_line(line: str) -> ShellCommand:
    """Classify one line: exact command words, else `key=value` with '=' not first, else unknown."""
    text = c_trim(line)
    if not text:
        return ShellCommand(ShellCommandKind.EMPTY)
    kind = COMMANDS.get(text)
    if kind is not None:
        return ShellCommand(kind, text)
    eq = text.find("=")
    if eq > 0:
        return ShellCommand(ShellCommandKind.SET, text, c_trim(text[:eq]), c_trim(text[eq + 1:]))
    return ShellCommand(ShellCommandKind.UNKNOWN, text)


@dataclass(frozen=True)
class SetResult:
    """Outcome of `key=value`: known (then the caller pushes motion and saves all) and a message."""

    ok: bool
    section: str | None
    message: str


def apply_set(cfg: AppConfig, key: str, value: str) -> SetResult:
    """Apply `key=value` with the file conversions; any file key except pairing_key."""
    found = find_key(key)
    if found is None or not found[1].serial_settable:
        return SetResult(False, None, f"Unknown key: {key} (type 'help' for the list); not saved")
    section, spec = found
    conv = convert(spec, value)
    if conv.applied:
        setattr(getattr(cfg, section.attr), spec.field, conv.value)
    shown = format_value(spec, getattr(getattr(cfg, section.attr), spec.field))
    note = f" ({'; '.join(conv.notes)})" if conv.notes else ""
    return SetResult(True, section.name, f"Set {section.name}.{key}={shown}{note}; saving")


def format_config_list(cfg: AppConfig) -> list[str]:
    """Lines for `list`: every key, passwords in clear, pairing_key only as set/unset."""
    out = []
    for fmt, attr, fld in LIST_LINES:
        if attr is None:
            out.append(fmt)
            continue
        value = getattr(getattr(cfg, attr), fld)
        if fld == "pairing_key":
            value = "(set, hidden)" if value else "(unset)"
        elif isinstance(value, bool):
            value = "1" if value else "0"
        out.append(c_format(fmt, value).rstrip("\n"))
    return out


def help_lines() -> list[str]:
    """Lines for `help`."""
    return list(HELP_LINES)


def random_hex16(rng: random.Random) -> str:
    """16 lower-case hex digits (8 random bytes), as ESPNOW_INIT prints them."""
    return "".join(f"{rng.getrandbits(8):02x}" for _ in range(8))


def espnow_provision(cfg: AppConfig, rng: random.Random, enable: bool) -> tuple[str, str]:
    """`espnow_init` (enable=True) / `regenerate_key`: id if empty, always a new key."""
    if not cfg.system.device_id:
        cfg.system.device_id = random_hex16(rng)
    cfg.system.pairing_key = random_hex16(rng)
    if enable:
        cfg.system.espnow_enabled = True
    return cfg.system.device_id, cfg.system.pairing_key


def espnow_off(cfg: AppConfig) -> None:
    """`espnow_off`: back to Wi-Fi mode at the next boot."""
    cfg.system.espnow_enabled = False


def provisioning_line(device_id: str, key: str, mac: bytes, channel: int,
                      fw: int = FW_VERSION) -> str:
    """The line `espnow_init` prints: ESPNOW_INIT id=.. key=.. mac=(12 lower hex) ch=.. fw=.."""
    return shell_line("espnow_init_line", device_id, key, mac.hex(), channel, fw)
