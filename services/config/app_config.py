"""Runtime configuration structs (AppConfig.h) and each config file's key table, as data.

Source: firmware-config.md sections 3 and 4. Field names are the file keys. Float fields hold
binary32 values (the firmware's `float`). The loader never validates ranges: the `clamp` column
records what each consumer does with the value, and `consumer_*` helpers implement those rules.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field, fields
from enum import Enum

from services.config.c_numbers import f32


class ValueType(Enum):
    """How a key's text is converted (firmware-config.md section 2)."""

    BOOL = "bool"
    U32 = "uint32"
    U8 = "uint8"
    F32 = "float"
    STR = "string"


@dataclass
class WifiRuntimeConfig:
    """/config/wifi.cfg (AppConfig.h:7-19)."""

    sta_enabled: bool = False
    sta_ssid: str = ""
    sta_password: str = ""
    ap_enabled: bool = True
    ap_ssid: str = "bugbot_setup"
    ap_password: str = "bugbot123"
    hostname: str = "bugbot"
    mdns_enabled: bool = True
    connect_timeout_ms: int = 15000
    wifi_sleep: bool = True


@dataclass
class MotionRuntimeConfig:
    """/config/motion.cfg (AppConfig.h:22-35)."""

    field_centric: bool = True
    max_linear_speed: float = f32(1.0)
    max_rot_speed: float = f32(1.0)
    input_deadband: float = f32(0.05)
    control_rate_hz: int = 50
    teleop_timeout_ms: int = 500
    heading_hold_enabled: bool = True
    heading_kp: float = f32(0.010)
    heading_ki: float = f32(0.0)
    heading_kd: float = f32(0.020)
    slew_limit_enabled: bool = True
    slew_rate: float = f32(2.0)


@dataclass
class SystemRuntimeConfig:
    """/config/system.cfg (AppConfig.h:38-60)."""

    boot_delay_ms: int = 300
    serial_baud: int = 921600
    safe_boot_on_config_error: bool = True
    log_to_sd: bool = False
    telemetry_rate_hz: int = 5
    ui_update_rate_hz: int = 10
    start_web_ui_on_boot: bool = True
    midi_enabled: bool = True
    udp_messages_enabled: bool = True
    auto_peripheral_power: bool = True
    peripheral_idle_timeout_ms: int = 1200
    peripheral_power_on_settle_ms: int = 12
    espnow_enabled: bool = False
    espnow_channel: int = 1
    device_id: str = ""
    pairing_key: str = ""


@dataclass
class ArenaRuntimeConfig:
    """/config/arena.cfg (AppConfig.h, arena section); no consumer in this build."""

    width_mm: float = f32(555.0)
    height_mm: float = f32(355.0)
    tag_center_from_corner_mm: float = f32(33.5)
    tag_size_mm: float = f32(50.0)


@dataclass
class AppConfig:
    """The whole runtime config (`runtimeCfg`, main.cpp:72)."""

    wifi: WifiRuntimeConfig = field(default_factory=WifiRuntimeConfig)
    motion: MotionRuntimeConfig = field(default_factory=MotionRuntimeConfig)
    system: SystemRuntimeConfig = field(default_factory=SystemRuntimeConfig)
    arena: ArenaRuntimeConfig = field(default_factory=ArenaRuntimeConfig)

    def copy(self) -> AppConfig:
        """Deep copy (the firmware copies the struct by value)."""
        return copy.deepcopy(self)


@dataclass(frozen=True)
class KeySpec:
    """One config key: text key, conversion, struct field, default, write and consumer rules."""

    key: str
    type: ValueType
    field: str
    default: bool | int | float | str
    decimals: int | None = None  # fixed decimals when written (floats only)
    applied: str = "boot"  # boot / live / snap / "-" (unused)
    clamp: str = ""  # consumer-side range/clamping, as the spec states (the loader has none)
    blank_after: bool = False  # the written file has a blank line after this key
    serial_settable: bool = True  # `key=value` on the serial shell accepts it


@dataclass(frozen=True)
class SectionSpec:
    """One config file: section name, path, title line, struct attribute and key table."""

    name: str
    path: str
    title: str
    attr: str
    keys: tuple[KeySpec, ...]

    def key(self, name: str) -> KeySpec | None:
        """Look a key up by its exact, case-sensitive name."""
        return _KEY_INDEX[self.name].get(name)


def _default(cls: type, name: str) -> bool | int | float | str:
    return {f.name: f.default for f in fields(cls)}[name]


def _k(cls: type, key: str, vtype: ValueType, **kw: object) -> KeySpec:
    return KeySpec(key=key, type=vtype, field=key, default=_default(cls, key), **kw)  # type: ignore[arg-type]


B, U32, U8, F, S = ValueType.BOOL, ValueType.U32, ValueType.U8, ValueType.F32, ValueType.STR
W, M, Y, A = WifiRuntimeConfig, MotionRuntimeConfig, SystemRuntimeConfig, ArenaRuntimeConfig

WIFI = SectionSpec("wifi", "/config/wifi.cfg", "# Wi-Fi configuration", "wifi", (
    _k(W, "sta_enabled", B, clamp="forced 0 when sta_ssid is empty (at load and reload)"),
    _k(W, "sta_ssid", S),
    _k(W, "sta_password", S, blank_after=True),
    _k(W, "ap_enabled", B),
    _k(W, "ap_ssid", S),
    _k(W, "ap_password", S, blank_after=True,
       clamp="1-7 characters: the radio rejects it and the AP fails (no validation)"),
    _k(W, "hostname", S),
    _k(W, "mdns_enabled", B),
    _k(W, "connect_timeout_ms", U32, clamp="polled every 50 ms; 0 = no wait"),
    _k(W, "wifi_sleep", B),
))

MOTION = SectionSpec("motion", "/config/motion.cfg", "# Motion configuration", "motion", (
    _k(M, "field_centric", B, applied="live"),
    _k(M, "max_linear_speed", F, decimals=3, applied="live", clamp="<=0 or NaN -> 1.0"),
    _k(M, "max_rot_speed", F, decimals=3, applied="live", clamp="<=0 or NaN -> 1.0"),
    _k(M, "input_deadband", F, decimals=3, applied="snap", clamp="clamped to 0..1"),
    _k(M, "control_rate_hz", U32, applied="snap+live",
       clamp="wait 1000/N ms (0 -> 20 ms, >1000 -> 0 ms); slew dt 1/N s (0 -> 0.02 s)"),
    _k(M, "teleop_timeout_ms", U32, applied="live", clamp="0 disables"),
    _k(M, "heading_hold_enabled", B, applied="live"),
    _k(M, "heading_kp", F, decimals=6, applied="snap"),
    _k(M, "heading_ki", F, decimals=6, applied="-", clamp="unused"),
    _k(M, "heading_kd", F, decimals=6, applied="snap"),
    _k(M, "slew_limit_enabled", B, applied="live"),
    _k(M, "slew_rate", F, decimals=3, applied="live",
       clamp="step = max(0.01, slew_rate / control_rate_hz) per iteration"),
))

SYSTEM = SectionSpec("system", "/config/system.cfg", "# System configuration", "system", (
    _k(Y, "boot_delay_ms", U32, clamp="negative wraps to ~49 days"),
    _k(Y, "serial_baud", U32, applied="-", clamp="unused (Serial fixed at 115200)"),
    _k(Y, "safe_boot_on_config_error", B, applied="-", clamp="only gates a log line"),
    _k(Y, "log_to_sd", B, applied="-", clamp="unused"),
    _k(Y, "telemetry_rate_hz", U32, clamp="pose period 1000/N ms (0 -> 1000 ms)"),
    _k(Y, "ui_update_rate_hz", U32, applied="-", clamp="unused"),
    _k(Y, "start_web_ui_on_boot", B, applied="-", clamp="unused"),
    _k(Y, "midi_enabled", B),
    _k(Y, "udp_messages_enabled", B),
    _k(Y, "auto_peripheral_power", B, applied="boot+live"),
    _k(Y, "peripheral_idle_timeout_ms", U32),
    _k(Y, "peripheral_power_on_settle_ms", U32),
    _k(Y, "espnow_enabled", B, applied="boot+live"),
    _k(Y, "espnow_channel", U8, clamp="0 -> 1; invalid channels not checked"),
    _k(Y, "device_id", S, clamp="first 16 chars as hex pairs, non-hex = 0, <16 -> all zeros"),
    _k(Y, "pairing_key", S, serial_settable=False, clamp="same parsing as device_id"),
))

ARENA = SectionSpec("arena", "/config/arena.cfg", "# Arena dimensions and tag layout", "arena", (
    _k(A, "width_mm", F, decimals=1, applied="-", clamp="portal raises to >=100"),
    _k(A, "height_mm", F, decimals=1, applied="-", clamp="portal raises to >=100"),
    _k(A, "tag_center_from_corner_mm", F, decimals=1, applied="-"),
    _k(A, "tag_size_mm", F, decimals=1, applied="-",
       clamp="unused; AprilTag range uses a fixed 37.5 mm tag"),
))

del B, U32, U8, F, S, W, M, Y, A

SECTIONS: tuple[SectionSpec, ...] = (WIFI, MOTION, SYSTEM, ARENA)
"""Parse order at load/reload and write order of saveAll: wifi, motion, system, arena."""

DEFAULT_CREATION_ORDER: tuple[SectionSpec, ...] = (WIFI, MOTION, ARENA, SYSTEM)
"""Order in which missing files are created with defaults at boot."""

LOADED_SECTIONS = frozenset({"wifi", "motion", "system"})
"""Sections whose successful parse makes the config count as "loaded" (arena is ignored)."""

_KEY_INDEX = {s.name: {k.key: k for k in s.keys} for s in SECTIONS}


def section_by_name(name: str) -> SectionSpec:
    """Return the section spec called `name` (wifi, motion, system, arena)."""
    return {s.name: s for s in SECTIONS}[name]


def find_key(key: str) -> tuple[SectionSpec, KeySpec] | None:
    """Find which file a key belongs to (keys are unique across files)."""
    for section in SECTIONS:
        spec = section.key(key)
        if spec is not None:
            return section, spec
    return None


def apply_empty_ssid_rule(cfg: AppConfig) -> None:
    """If sta_ssid is empty force sta_enabled off (ConfigService.cpp:145-147)."""
    if cfg.wifi.sta_ssid == "":
        cfg.wifi.sta_enabled = False


# Consumer rules (what the code that reads each value does with it).

def consumer_speed_limit(limit: float) -> float:
    """MotionService: a max speed <= 0 (or NaN) is replaced by 1.0."""
    return limit if limit > 0 else 1.0


def consumer_deadband(value: float) -> float:
    """MotionService: the deadband is clamped to 0..1 (NaN passes, as C comparisons do)."""
    return 0.0 if value < 0 else 1.0 if value > 1 else value


def consumer_motion_wait_ms(control_rate_hz: int) -> int:
    """MotionService wait timeout: 1000/N ms integer division, 0 -> 20 ms."""
    return 1000 // control_rate_hz if control_rate_hz else 20


def consumer_slew_step(slew_rate: float, control_rate_hz: int) -> float:
    """MotionService slew step per iteration: max(0.01, slew_rate * (1/N)), N = 0 -> dt 0.02."""
    dt = f32(1.0 / control_rate_hz) if control_rate_hz else f32(0.02)
    step = f32(slew_rate * dt)
    return step if step > 0.01 else f32(0.01)


def consumer_telemetry_period_ms(telemetry_rate_hz: int) -> int:
    """net_tx pose period: 1000/N ms integer division, 0 -> 1000 ms."""
    return 1000 // telemetry_rate_hz if telemetry_rate_hz else 1000


def consumer_espnow_channel(channel: int) -> int:
    """EspNowService: channel 0 is treated as 1; others are used unchecked."""
    return channel or 1


_HEX = {c: int(c, 16) for c in "0123456789abcdefABCDEF"}


def consumer_hex_id(text: str) -> bytes:
    """EspNowService id/key parse: first 16 chars as hex pairs, non-hex = 0, shorter -> zeros."""
    raw = text.encode("utf-8", "surrogateescape")
    if len(raw) < 16:
        return bytes(8)
    nib = [_HEX.get(chr(b), 0) for b in raw[:16]]
    return bytes((nib[2 * i] << 4) | nib[2 * i + 1] for i in range(8))
