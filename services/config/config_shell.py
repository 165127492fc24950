"""Serial-shell config commands (main.cpp:947-1071) as pure functions: line assembly, parse, apply.

The loop task feeds Serial bytes to `SerialLineReader`, classifies each line with
`parse_shell_line` and, for `key=value`, calls `apply_set`; saving, motion push and restarts stay
with the caller. Message texts are the emulator's own (the spec does not quote the firmware's).
"""

from __future__ import annotations

import random
from dataclasses import dataclass
from enum import Enum

from services.config.app_config import SECTIONS, AppConfig, find_key
from services.config.c_numbers import c_trim
from services.config.config_values import convert, format_value

MAX_LINE_CHARS = 256
PASSWORD_KEYS = frozenset({"sta_password", "ap_password"})
FW_VERSION = 1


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
    for section in SECTIONS:
        out.append(f"[{section.name}]")
        values = getattr(cfg, section.attr)
        for spec in section.keys:
            value = getattr(values, spec.field)
            shown = ("set" if value else "unset") if spec.key == "pairing_key" \
                else format_value(spec, value)
            out.append(f"  {spec.key}={shown}")
    return out


def help_lines() -> list[str]:
    """Lines for `help`: the commands and the settable keys."""
    out = ["Commands: list | save | reload | key=value | espnow_init | regenerate_key | "
           "espnow_off | flash | camera_on | camera_off | temp | help"]
    for section in SECTIONS:
        keys = " ".join(s.key for s in section.keys if s.serial_settable)
        out.append(f"  {section.name}: {keys}")
    return out


def random_hex16(rng: random.Random) -> str:
    """16 upper-case hex digits (8 random bytes)."""
    return "".join(f"{rng.getrandbits(8):02X}" for _ in range(8))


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
    """The line `espnow_init` prints: ESPNOW_INIT id=.. key=.. mac=.. ch=.. fw=.."""
    return f"ESPNOW_INIT id={device_id} key={key} mac={mac.hex().upper()} ch={channel} fw={fw}"
