"""Scenario files (TOML): arena, obstacles, tags, pose, drive and sensors, timeline, faults.

`parse_scenario(text, name)` and `load_scenario(path)` validate against the field tables below and
return frozen dataclasses; `default_scenario()` reads the built-in world/default_scenario.toml.
Every validation error is a `ScenarioError` naming the key, the value and the line in the file.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path as FsPath
from typing import Any, ClassVar

from world.toml_lines import Path, key_lines, line_deeper_than, line_of

NS_PER_MS = 1_000_000
TAG_IDS = range(30)  # tag16h5 has 30 codes

# DriveDir of DriveDefs.hpp (svc-motion-odom.md §2.1, protocol-ws.md): name -> value
DRIVE_DIRS: dict[str, int] = {
    "stop": 0, "fwd": 1, "back": 2, "strafel": 3, "strafer": 4, "turnl": 5, "turnr": 6,
}
FAULT_DEVICES = ("bus", "bmi270", "vl53l5cx", "pca9685")
FAULT_KINDS = ("addr_nack", "data_nack", "timeout", "sda_stuck", "corrupt", "power_loss")
COMMANDS = ("vector", "control", "text", "espnow", "serial", "midi")
MIDI_KINDS = ("note_on", "note_off", "cc", "pitch_bend")
# ESP-NOW frames a host dongle sends (protocol-ws.md section 6) and the COMMAND sub-types
ESPNOW_MSGS = ("probe", "blink", "claim", "command", "heartbeat", "release")
ESPNOW_SUBS = ("drive", "drive_vec", "stop", "led", "servo", "buzzer", "read", "photo")
ESPNOW_SENSORS = ("distance", "heading", "pose", "battery")
DEFAULT_DONGLE_MAC = "02b0660000a1"  # a locally administered MAC for the emulated dongle


class ScenarioError(ValueError):
    """A scenario file is malformed; the message names key, value and line."""

    def __init__(self, message: str, key: str | None = None, value: Any = None,
                 line: int | None = None, source: str = "") -> None:
        super().__init__(message)
        self.key, self.value, self.line, self.source = key, value, line, source


# ---------------------------------------------------------------- dataclasses (read by all layers)

@dataclass(frozen=True)
class TagOverride:
    """Change (or remove) one tag of the arena layout."""

    id: int
    x_mm: float | None = None
    y_mm: float | None = None
    face_deg: float | None = None
    z_mm: float | None = None
    size_mm: float | None = None
    enabled: bool = True


@dataclass(frozen=True)
class TagSpec:
    """An extra tag: centre position, face direction (outward normal), optional size/height."""

    id: int
    x_mm: float
    y_mm: float
    face_deg: float
    z_mm: float | None = None
    size_mm: float | None = None


@dataclass(frozen=True)
class ArenaSpec:
    """Arena rectangle (0..width along x, 0..height along y) and its wall tags.

    `tag_size_mm` is the printed tag including its white border (arena.cfg's 50 mm); the black
    square a detector measures is 6/8 of it (37.5 mm, the size the firmware assumes).
    """

    width_mm: float = 555.0
    height_mm: float = 355.0
    wall_height_mm: float = 300.0
    layout: str = "firmware"
    tag_size_mm: float = 50.0
    tag_z_mm: float = 45.0
    tags: tuple[TagOverride, ...] = ()


@dataclass(frozen=True)
class ObstacleSpec:
    """A static box (width along its own x, depth along its y, turned by yaw) or cylinder."""

    kind: str
    x_mm: float
    y_mm: float
    height_mm: float = 100.0
    width_mm: float = 0.0
    depth_mm: float = 0.0
    yaw_deg: float = 0.0
    radius_mm: float = 0.0
    shade: int = 140


@dataclass(frozen=True)
class PoseSpec:
    """Initial robot pose in the arena frame (x forward at yaw 0, y left, yaw CCW)."""

    x_mm: float
    y_mm: float
    yaw_deg: float = 0.0


@dataclass(frozen=True)
class DriveSpec:
    """Drive plant (world-robot.md): speeds at full command and the imperfections."""

    linear_speed_mm_s: float = 500.0
    yaw_rate_rad_s: float = 3.0
    variation: bool = True  # master switch for gains, coupling and vibration
    gain_min: float = 0.7
    gain_max: float = 1.3
    coupling: float = 0.25
    vibration: float = 0.06
    lag: float = 0.4  # first-order lag coefficient per control step; 1.0 = no lag
    control_step_ms: float = 20.0
    seed: int | None = None  # None: the scenario seed
    gains: tuple[float, float, float, float] | None = None  # fixed BR, FR, BL, FL gains
    cross_terms: tuple[float, float, float, float] | None = None  # fixed L>R, T>R, R>L, R>T


@dataclass(frozen=True)
class PhysicsSpec:
    """Fixed physics step and contact friction."""

    step_ms: float = 1.0
    wall_friction: float = 0.3

    @property
    def step_ns(self) -> int:
        """Step length in integer nanoseconds."""
        return round(self.step_ms * NS_PER_MS)


@dataclass(frozen=True)
class ToFSpec:
    """VL53L5CX mount and range model (dev-vl53l5cx.md §10, §12)."""

    x_mm: float = 40.0
    y_mm: float = 0.0
    z_mm: float = 50.0
    yaw_deg: float = 0.0
    pitch_deg: float = 0.0
    fov_deg: float = 45.0
    max_range_mm: float = 1900.0
    corner_max_range_mm: float = 1600.0
    min_range_mm: float = 20.0
    noise: bool = True
    sigma_near_mm: float = 6.0
    sigma_rel: float = 0.025
    dropout: float = 0.1
    flip_lr: bool = False
    flip_ud: bool = False
    freq_mode: str = "reject"
    """How the chip model answers a ranging rate outside 1-15 Hz at 8x8 (1-60 Hz at 4x4): the
    ULD does no range check and the real chip's answer is not known from any code, so this is
    a modelling choice: "reject" (default) answers the DCI write with an error and keeps 15 Hz,
    "lenient" stores the rate (the ULD reads it back) but ranges at most at the maximum."""


@dataclass(frozen=True)
class SdCardSpec:
    """The microSD slot (devices/sd_card.py): empty by default."""

    inserted: bool = False
    size_mb: int = 4096


@dataclass(frozen=True)
class SerialSpec:
    """The USB-CDC (HWCDC) Serial port and its host (emu/hwcdc.py, a documented cost)."""

    host_attached: bool = False
    """A host has the port open and reads it (this also makes USB present on GPIO1)."""
    drain_bytes_per_s: float = 256_000.0
    """How fast the host drains the 256-byte TX buffer (estimate; USB full speed allows more)."""
    tx_buffer_bytes: int = 256
    """HWCDC's TX ring buffer (arduino-esp32's default)."""


@dataclass(frozen=True)
class CameraSpec:
    """Camera mount, optics and rendering (svc-vision.md §3, §5.1)."""

    x_mm: float = 55.0
    y_mm: float = 0.0
    z_mm: float = 45.0
    pitch_deg: float = 0.0
    fov_h_deg: float = 66.0
    gain: float = 1.0
    brightness_noise: float = 0.0  # standard deviation in grey levels
    motion_blur: bool = False
    exposure_ms: float = 10.0
    supersample: int = 3
    background_shade: int = 60
    floor_shade: int = 95
    wall_shade: int = 170
    tag_white: int = 235
    tag_black: int = 25


@dataclass(frozen=True)
class VectorCommand:
    """Host motion vector (long forward +, lat right +, rot CCW +)."""

    long: float = 0.0
    lat: float = 0.0
    rot: float = 0.0
    kind: ClassVar[str] = "vector"


@dataclass(frozen=True)
class ControlCommand:
    """Host discrete drive command (DriveDir value, speed)."""

    dir: int
    speed: float = 0.0
    kind: ClassVar[str] = "control"


@dataclass(frozen=True)
class TextCommand:
    """Host WebSocket text message."""

    text: str
    kind: ClassVar[str] = "text"


@dataclass(frozen=True)
class EspNowMessage:
    """An ESP-NOW frame from a host dongle (protocol-ws.md section 6).

    ``device_id``/``pairing_key`` None: the robot's own, as a host provisioned from its
    ``ESPNOW_INIT`` line has them; ``args`` are the COMMAND sub-type's arguments.
    """

    msg: str
    sub: str | None = None
    args: tuple[float | int, ...] = ()
    mac: str = DEFAULT_DONGLE_MAC
    device_id: str | None = None
    pairing_key: str | None = None
    kind: ClassVar[str] = "espnow"


@dataclass(frozen=True)
class SerialCommand:
    """A line typed into the robot's USB serial shell (a newline ends it)."""

    text: str
    kind: ClassVar[str] = "serial"


@dataclass(frozen=True)
class MidiCommand:
    """A MIDI channel message from a host on the robot's AppleMIDI session (emu/midi_net.py):
    ``number`` is the note or controller, ``value`` the velocity or controller value."""

    midi: str
    channel: int
    number: int = 0
    value: int = 0
    bend: int = 0
    kind: ClassVar[str] = "midi"


Command = VectorCommand | ControlCommand | TextCommand | EspNowMessage | SerialCommand \
    | MidiCommand


class _AtTime:
    """Something that happens at ``t_ms`` (milliseconds of virtual time)."""

    t_ms: float

    @property
    def t_ns(self) -> int:
        """Time in integer nanoseconds."""
        return round(self.t_ms * NS_PER_MS)


@dataclass(frozen=True)
class TimelineEntry(_AtTime):
    """A host command at a virtual time."""

    t_ms: float
    command: Command


@dataclass(frozen=True)
class FaultSpec(_AtTime):
    """A device or bus fault to inject at a virtual time."""

    t_ms: float
    device: str
    kind: str
    duration_ms: float | None = None
    count: int | None = None
    probability: float | None = None
    nth: int | None = None


@dataclass(frozen=True)
class Scenario:
    """A complete, validated scenario."""

    name: str
    seed: int = 1
    duration_ms: float = 15000.0
    arena: ArenaSpec = field(default_factory=ArenaSpec)
    robot: PoseSpec = field(default_factory=lambda: PoseSpec(277.5, 177.5))
    drive: DriveSpec = field(default_factory=DriveSpec)
    physics: PhysicsSpec = field(default_factory=PhysicsSpec)
    tof: ToFSpec = field(default_factory=ToFSpec)
    camera: CameraSpec = field(default_factory=CameraSpec)
    serial: SerialSpec = field(default_factory=SerialSpec)
    sdcard: SdCardSpec = field(default_factory=SdCardSpec)
    obstacles: tuple[ObstacleSpec, ...] = ()
    tags: tuple[TagSpec, ...] = ()
    timeline: tuple[TimelineEntry, ...] = ()
    faults: tuple[FaultSpec, ...] = ()
    source: str = ""
    profile: str | None = None  # firmware build profile (services/profiles.py); None: default

    @property
    def duration_ns(self) -> int:
        """Duration in integer nanoseconds."""
        return round(self.duration_ms * NS_PER_MS)


# ---------------------------------------------------------------- field tables

_REQUIRED = object()


@dataclass(frozen=True)
class Field:
    """One key of a table: kind ('float', 'int', 'bool', 'str', 'dir', 'floats4'), default, limits.

    Every numeric key has a finite lower and upper limit (`ge`/`gt` and `le`/`lt`): they keep the
    world physical (the arena walls hold the robot up to about 5e4 mm/s) and the work a scenario
    can ask for bounded. `max_len` bounds a string's length.
    """

    name: str
    kind: str
    default: Any = _REQUIRED
    ge: float | None = None
    gt: float | None = None
    le: float | None = None
    lt: float | None = None
    choices: tuple[str, ...] = ()
    max_len: int | None = None

    @property
    def numeric(self) -> bool:
        """Whether the key holds numbers (and so has a range)."""
        return self.kind in ("float", "int", "floats4", "dir")

    def range_text(self) -> str:
        """The range in interval notation, e.g. '(0, 20]'."""
        if self.kind == "dir":
            return "[0, 255] or a DriveDir name"
        lo = f"[{_g(self.ge)}" if self.ge is not None else f"({_g(self.gt)}"
        hi = f"{_g(self.le)}]" if self.le is not None else f"{_g(self.lt)})"
        return f"{lo}, {hi}"


def _g(x: float | None) -> str:
    """A limit as written in the reference (integers without a fraction)."""
    assert x is not None
    return str(int(x)) if float(x).is_integer() else f"{x:g}"


def _f(name: str, default: Any = _REQUIRED, **limits: Any) -> Field:
    """A float field."""
    return Field(name, "float", default, **limits)


def _i(name: str, default: Any = _REQUIRED, **limits: Any) -> Field:
    """An int field."""
    return Field(name, "int", default, **limits)


def _b(name: str, default: bool) -> Field:
    """A bool field."""
    return Field(name, "bool", default)


# Limits shared by many keys (mm, degrees, ms)
POS = {"ge": -100_000.0, "le": 100_000.0}  # a position anywhere within 100 m of the origin
MOUNT = {"ge": -500.0, "le": 500.0}  # a sensor offset on the 120 mm chassis
HEIGHT = {"gt": 0.0, "le": 5000.0}
SIZE = {"gt": 0.0, "le": 100_000.0}
ANGLE = {"ge": -360.0, "le": 360.0}
SHADE = {"ge": 0, "le": 255}
RANGE_MM = {"gt": 0.0, "le": 10_000.0}
SEED = {"ge": 0, "le": 2**32 - 1}
MAX_DURATION_MS = 3_600_000.0  # one hour of virtual time (a few minutes of wall time)
MAX_TEXT = 65_536  # characters in one host text frame
MAX_ENTRIES = {"obstacles": 200, "tags": 100, "arena.tags": 64, "timeline": 10_000,
               "faults": 1000}
"""Most entries of each array of tables (bounds the world's construction and the run's work)."""
MAX_FILE_BYTES = 2 * 1024 * 1024
MAX_NESTING = 8  # arrays or inline tables inside each other; the schema needs 1

TOP_FIELDS = (
    Field("name", "str", None, max_len=200), _i("seed", 1, **SEED),
    _f("duration_ms", 15000.0, gt=0, le=MAX_DURATION_MS),
    Field("profile", "str", None, choices=("seed", "shipped", "seed-udp")),
)
TOP_TABLES = ("arena", "robot", "drive", "physics", "tof", "camera", "serial", "sdcard")
TOP_ARRAYS = ("obstacles", "tags", "timeline", "faults")

ARENA_FIELDS = (
    _f("width_mm", 555.0, gt=0, le=20_000), _f("height_mm", 355.0, gt=0, le=20_000),
    _f("wall_height_mm", 300.0, **HEIGHT),
    Field("layout", "str", "firmware", choices=("firmware", "none")),
    _f("tag_size_mm", 50.0, gt=0, le=1000), _f("tag_z_mm", 45.0, **HEIGHT),
)
TAG_OVERRIDE_FIELDS = (
    _i("id", ge=0, le=29), _f("x_mm", None, **POS), _f("y_mm", None, **POS),
    _f("face_deg", None, **ANGLE), _f("z_mm", None, **HEIGHT), _f("size_mm", None, gt=0, le=1000),
    _b("enabled", True),
)
TAG_FIELDS = (
    _i("id", ge=0, le=29), _f("x_mm", **POS), _f("y_mm", **POS), _f("face_deg", **ANGLE),
    _f("z_mm", None, **HEIGHT), _f("size_mm", None, gt=0, le=1000),
)
OBSTACLE_FIELDS = (
    Field("kind", "str", choices=("box", "cylinder")), _f("x_mm", **POS), _f("y_mm", **POS),
    _f("height_mm", 100.0, **HEIGHT), _f("width_mm", None, **SIZE), _f("depth_mm", None, **SIZE),
    _f("yaw_deg", 0.0, **ANGLE), _f("radius_mm", None, **SIZE), _i("shade", 140, **SHADE),
)
OBSTACLE_KIND_KEYS = {"box": ("width_mm", "depth_mm"), "cylinder": ("radius_mm",)}
ROBOT_FIELDS = (_f("x_mm", None, **POS), _f("y_mm", None, **POS), _f("yaw_deg", 0.0, **ANGLE))
DRIVE_FIELDS = (
    _f("linear_speed_mm_s", 500.0, ge=0, le=5000), _f("yaw_rate_rad_s", 3.0, ge=0, le=50),
    _b("variation", True), _f("gain_min", 0.7, gt=0, le=10), _f("gain_max", 1.3, gt=0, le=10),
    _f("coupling", 0.25, ge=0, le=1), _f("vibration", 0.06, ge=0, le=1),
    _f("lag", 0.4, gt=0, le=1), _f("control_step_ms", 20.0, ge=0.1, le=1000),
    _i("seed", None, **SEED), Field("gains", "floats4", None, gt=0, le=10),
    Field("cross_terms", "floats4", None, ge=-1, le=1),
)
PHYSICS_FIELDS = (_f("step_ms", 1.0, ge=0.1, le=20), _f("wall_friction", 0.3, ge=0, le=10))
TOF_FIELDS = (
    _f("x_mm", 40.0, **MOUNT), _f("y_mm", 0.0, **MOUNT), _f("z_mm", 50.0, gt=0, le=1000),
    _f("yaw_deg", 0.0, **ANGLE), _f("pitch_deg", 0.0, gt=-90, lt=90),
    _f("fov_deg", 45.0, gt=0, lt=90), _f("max_range_mm", 1900.0, **RANGE_MM),
    _f("corner_max_range_mm", 1600.0, **RANGE_MM), _f("min_range_mm", 20.0, ge=0, lt=10_000),
    _b("noise", True), _f("sigma_near_mm", 6.0, ge=0, le=1000), _f("sigma_rel", 0.025, ge=0, le=1),
    _f("dropout", 0.1, ge=0, le=1), _b("flip_lr", False), _b("flip_ud", False),
    Field("freq_mode", "str", "reject", choices=("reject", "lenient")),
)
CAMERA_FIELDS = (
    _f("x_mm", 55.0, **MOUNT), _f("y_mm", 0.0, **MOUNT), _f("z_mm", 45.0, gt=0, le=1000),
    _f("pitch_deg", 0.0, gt=-60, lt=60), _f("fov_h_deg", 66.0, ge=10, lt=170),
    _f("gain", 1.0, gt=0, le=100), _f("brightness_noise", 0.0, ge=0, le=255),
    _b("motion_blur", False), _f("exposure_ms", 10.0, ge=0, le=1000),
    _i("supersample", 3, ge=1, le=8), _i("background_shade", 60, **SHADE),
    _i("floor_shade", 95, **SHADE), _i("wall_shade", 170, **SHADE), _i("tag_white", 235, **SHADE),
    _i("tag_black", 25, **SHADE),
)
SERIAL_FIELDS = (
    _b("host_attached", False), _f("drain_bytes_per_s", 256_000.0, gt=0, le=12_000_000),
    _i("tx_buffer_bytes", 256, ge=1, le=1_048_576),
)
SDCARD_FIELDS = (_b("inserted", False), _i("size_mb", 4096, ge=1, le=2_097_152))
TIMELINE_FIELDS = (
    _f("t_ms", ge=0, le=MAX_DURATION_MS), Field("cmd", "str", choices=COMMANDS),
    _f("long", 0.0, ge=-1, le=1), _f("lat", 0.0, ge=-1, le=1), _f("rot", 0.0, ge=-1, le=1),
    Field("dir", "dir", None), _f("speed", None, ge=-1, le=1),
    Field("text", "str", None, max_len=MAX_TEXT),
    Field("msg", "str", None, choices=ESPNOW_MSGS), Field("sub", "str", None, choices=ESPNOW_SUBS),
    _i("r", 0, ge=0, le=255), _i("g", 0, ge=0, le=255), _i("b", 0, ge=0, le=255),
    _i("servo", 0, ge=0, le=255), _f("angle", 90.0, ge=-1000, le=1000),
    _i("freq_hz", 0, ge=0, le=65535), Field("sensor", "str", None, choices=ESPNOW_SENSORS),
    Field("mac", "str", DEFAULT_DONGLE_MAC, max_len=17),
    Field("device_id", "str", None, max_len=16), Field("pairing_key", "str", None, max_len=16),
    Field("midi", "str", None, choices=MIDI_KINDS), _i("channel", None, ge=1, le=16),
    _i("number", None, ge=0, le=127), _i("value", None, ge=0, le=127),
    _i("bend", None, ge=-8192, le=8191),
)
MIDI_KIND_KEYS = {"note_on": ("number", "value"), "note_off": ("number",),
                  "cc": ("number", "value"), "pitch_bend": ("bend",)}
"""The keys each MIDI message kind needs (note_off's value, the release velocity, may be given)."""
ESPNOW_KEYS = ("msg", "sub", "dir", "speed", "long", "lat", "rot", "r", "g", "b", "servo",
               "angle", "freq_hz", "sensor", "mac", "device_id", "pairing_key")
COMMAND_KEYS = {"vector": ("long", "lat", "rot"), "control": ("dir", "speed"), "text": ("text",),
                "espnow": ESPNOW_KEYS, "serial": ("text",),
                "midi": ("midi", "channel", "number", "value", "bend")}
ESPNOW_SUB_KEYS = {"drive": ("dir", "speed"), "drive_vec": ("long", "lat", "rot"), "stop": (),
                   "led": ("r", "g", "b"), "servo": ("servo", "angle"), "buzzer": ("freq_hz",),
                   "read": ("sensor",), "photo": ()}
"""The argument keys of each ESP-NOW COMMAND sub-type (the others are not used by it)."""
FAULT_FIELDS = (
    _f("t_ms", ge=0, le=MAX_DURATION_MS), Field("device", "str", choices=FAULT_DEVICES),
    Field("kind", "str", choices=FAULT_KINDS), _f("duration_ms", None, ge=0, le=MAX_DURATION_MS),
    _i("count", None, ge=1, le=1_000_000_000), _f("probability", None, ge=0, le=1),
    _i("nth", None, ge=1, le=1_000_000_000),
)

SCHEMA: dict[str, tuple[Field, ...]] = {
    "": TOP_FIELDS, "arena": ARENA_FIELDS, "arena.tags": TAG_OVERRIDE_FIELDS, "robot": ROBOT_FIELDS,
    "drive": DRIVE_FIELDS, "physics": PHYSICS_FIELDS, "tof": TOF_FIELDS, "camera": CAMERA_FIELDS,
    "serial": SERIAL_FIELDS, "sdcard": SDCARD_FIELDS,
    "obstacles": OBSTACLE_FIELDS, "tags": TAG_FIELDS, "timeline": TIMELINE_FIELDS,
    "faults": FAULT_FIELDS,
}
"""Every table of a scenario file (dotted name; "" is the top level) and its keys."""


# ---------------------------------------------------------------- reader

def _dotted(path: Path) -> str:
    """('timeline', 2, 'speed') -> 'timeline[2].speed'."""
    out = ""
    for part in path:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else part)
    return out


class _Reader:
    """Validates raw tomllib data against field tables, reporting lines from the text."""

    def __init__(self, text: str, source: str) -> None:
        self.lines = key_lines(text)
        self.source = source

    def fail(self, path: Path, value: Any, problem: str, at: Path | None = None) -> None:
        """Raise a ScenarioError for `path` (on the line of `at`, when given)."""
        line = line_of(self.lines, path if at is None else at)
        where = f"{self.source}:{line if line is not None else '?'}"
        shown = "<missing>" if value is _REQUIRED else _shown(value)
        raise ScenarioError(f"{where}: {_dotted(path)} = {shown}: {problem}",
                            key=_dotted(path), value=None if value is _REQUIRED else value,
                            line=line, source=self.source)

    def table(self, raw: Any, path: Path, fields: tuple[Field, ...],
              extra: tuple[str, ...] = ()) -> dict[str, Any]:
        """Validate one table; unknown keys are errors; returns name -> value (defaults filled)."""
        if not isinstance(raw, dict):
            self.fail(path, raw, "must be a table")
        known = tuple(f.name for f in fields) + extra
        for key, value in raw.items():
            if key not in known:
                self.fail(path + (key,), value, f"unknown key (known: {', '.join(known)})")
        return {f.name: self.value(raw, path, f) for f in fields}

    def array(self, raw: Any, path: Path) -> list[Any]:
        """An array of tables, at most MAX_ENTRIES of them."""
        if not isinstance(raw, list):
            self.fail(path, raw, "must be an array of tables ([[...]])")
        most = MAX_ENTRIES[_dotted(path)]
        if len(raw) > most:
            self.fail(path, f"<{len(raw)} entries>", f"at most {most} entries (a bound on the "
                      f"world's construction and the run's work)", at=path + (most,))
        return raw

    def value(self, raw: dict[str, Any], path: Path, f: Field) -> Any:
        """Validate one value (or supply its default)."""
        key_path = path + (f.name,)
        if f.name not in raw:
            if f.default is _REQUIRED:
                self.fail(key_path, _REQUIRED, "required key missing")
            return f.default
        v = raw[f.name]
        if f.kind == "floats4":
            if not (isinstance(v, list) and len(v) == 4 and all(_is_number(x) for x in v)):
                self.fail(key_path, v, "must be an array of 4 numbers")
            for x in v:
                self._number(key_path, v, x, f)
            return tuple(float(x) for x in v)
        if f.kind == "dir":
            return self._dir(key_path, v)
        if f.kind == "bool":
            if not isinstance(v, bool):
                self.fail(key_path, v, "must be true or false")
            return v
        if f.kind == "str":
            if not isinstance(v, str):
                self.fail(key_path, v, "must be a string")
            if f.choices and v not in f.choices:
                self.fail(key_path, v, f"must be one of {', '.join(f.choices)}")
            if f.max_len is not None and len(v) > f.max_len:
                self.fail(key_path, v, f"at most {f.max_len} characters, not {len(v)}")
            return v
        if f.kind == "int":
            if isinstance(v, bool) or not isinstance(v, int):
                self.fail(key_path, v, f"must be an integer in {f.range_text()}")
            self._limits(key_path, v, v, f)
            return v
        if not _is_number(v):
            self.fail(key_path, v, f"must be a number in {f.range_text()}")
        self._number(key_path, v, v, f)
        return float(v)

    def _number(self, path: Path, shown: Any, x: int | float, f: Field) -> None:
        """A finite number within the field's limits (ints are compared exactly, never
        converted first: 10**400 is out of range, not an OverflowError)."""
        if isinstance(x, float) and not math.isfinite(x):
            self.fail(path, shown, f"must be a finite number in {f.range_text()}")
        self._limits(path, shown, x, f)

    def _limits(self, path: Path, shown: Any, x: int | float, f: Field) -> None:
        """Check the numeric limits of a field."""
        for bound, ok in ((f.ge, lambda b: x >= b), (f.gt, lambda b: x > b),
                          (f.le, lambda b: x <= b), (f.lt, lambda b: x < b)):
            if bound is not None and not ok(bound):
                self.fail(path, shown, f"must be in {f.range_text()}")

    def _dir(self, path: Path, v: Any) -> int:
        """A DriveDir name (case-insensitive) or a number 0..255 (the wire's u8)."""
        if isinstance(v, str):
            if v.lower() not in DRIVE_DIRS:
                self.fail(path, v, f"must be a number 0..255 or one of {', '.join(DIR_NAMES)}")
            return DRIVE_DIRS[v.lower()]
        if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= 255:
            self.fail(path, v, f"must be a number 0..255 or one of {', '.join(DIR_NAMES)}")
        return v


DIR_NAMES = ("Stop", "Fwd", "Back", "StrafeL", "StrafeR", "TurnL", "TurnR")


def _is_number(v: Any) -> bool:
    """An int or float but not a bool."""
    return isinstance(v, int | float) and not isinstance(v, bool)


def _shown(value: Any, most: int = 80) -> str:
    """`repr(value)`, cut to `most` characters (a bad value may be a 5,000-deep list)."""
    try:
        text = repr(value)
    except (RecursionError, ValueError):  # too deep, or an int too long to print
        text = f"<{type(value).__name__}>"
    return text if len(text) <= most else text[: most - 3] + "..."


# ---------------------------------------------------------------- building

def parse_scenario(text: str, name: str = "scenario", source: str | None = None) -> Scenario:
    """Parse and validate scenario TOML text; `name` is used when the file sets none."""
    source = source or name
    _prescan(text, source)
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        m = re.search(r"line (\d+)", str(exc))
        line = int(m.group(1)) if m else None
        shown = text.splitlines()[line - 1].strip() if line and line <= len(text.splitlines()) \
            else None
        raise ScenarioError(f"{source}:{line or '?'}: TOML syntax error: {exc} in {shown!r}",
                            value=shown, line=line, source=source) from None
    except RecursionError:  # nesting the scan above did not see (it skips strings)
        raise ScenarioError(f"{source}:?: arrays or inline tables nested too deeply",
                            source=source) from None
    r = _Reader(text, source)
    top = r.table(raw, (), TOP_FIELDS, TOP_TABLES + TOP_ARRAYS)
    arena = _arena(r, raw.get("arena", {}))
    scenario = Scenario(
        name=top["name"] or name,
        seed=top["seed"],
        duration_ms=top["duration_ms"],
        arena=arena,
        robot=_robot(r, raw.get("robot", {}), arena),
        drive=_drive(r, raw.get("drive", {})),
        physics=_physics(r, raw.get("physics", {})),
        tof=_tof(r, raw.get("tof", {})),
        camera=CameraSpec(**r.table(raw.get("camera", {}), ("camera",), CAMERA_FIELDS)),
        serial=SerialSpec(**r.table(raw.get("serial", {}), ("serial",), SERIAL_FIELDS)),
        sdcard=SdCardSpec(**r.table(raw.get("sdcard", {}), ("sdcard",), SDCARD_FIELDS)),
        obstacles=tuple(_obstacle(r, o, ("obstacles", i))
                        for i, o in enumerate(r.array(raw.get("obstacles", []), ("obstacles",)))),
        tags=tuple(TagSpec(**r.table(t, ("tags", i), TAG_FIELDS))
                   for i, t in enumerate(r.array(raw.get("tags", []), ("tags",)))),
        timeline=_timeline(r, raw.get("timeline", []), top["duration_ms"]),
        faults=_faults(r, raw.get("faults", []), top["duration_ms"]),
        source=source,
        profile=top["profile"],
    )
    return scenario


def _arena(r: _Reader, raw: Any) -> ArenaSpec:
    """The [arena] table with its [[arena.tags]] overrides."""
    values = r.table(raw, ("arena",), ARENA_FIELDS, ("tags",))
    overrides = tuple(TagOverride(**r.table(t, ("arena", "tags", i), TAG_OVERRIDE_FIELDS))
                      for i, t in enumerate(r.array(raw.get("tags", []), ("arena", "tags"))))
    return ArenaSpec(**values, tags=overrides)


def _robot(r: _Reader, raw: Any, arena: ArenaSpec) -> PoseSpec:
    """The [robot] initial pose (default: arena centre), which must lie inside the arena."""
    v = r.table(raw, ("robot",), ROBOT_FIELDS)
    x = arena.width_mm / 2 if v["x_mm"] is None else v["x_mm"]
    y = arena.height_mm / 2 if v["y_mm"] is None else v["y_mm"]
    margin = 60.0  # half the chassis
    if not margin <= x <= arena.width_mm - margin:
        r.fail(("robot", "x_mm"), x, f"robot must fit inside the arena: "
               f"{margin:g} <= x_mm <= {arena.width_mm - margin:g}")
    if not margin <= y <= arena.height_mm - margin:
        r.fail(("robot", "y_mm"), y, f"robot must fit inside the arena: "
               f"{margin:g} <= y_mm <= {arena.height_mm - margin:g}")
    return PoseSpec(x, y, v["yaw_deg"])


def _drive(r: _Reader, raw: Any) -> DriveSpec:
    """The [drive] table; gain_min must not exceed gain_max."""
    v = r.table(raw, ("drive",), DRIVE_FIELDS)
    if v["gain_min"] > v["gain_max"]:
        r.fail(("drive", "gain_min"), v["gain_min"], f"must be <= gain_max ({v['gain_max']:g})")
    return DriveSpec(**v)


def _tof(r: _Reader, raw: Any) -> ToFSpec:
    """The [tof] table; the minimum range must lie below both maximum ranges."""
    v = r.table(raw, ("tof",), TOF_FIELDS)
    for top in ("max_range_mm", "corner_max_range_mm"):
        if v["min_range_mm"] >= v[top]:
            r.fail(("tof", "min_range_mm"), v["min_range_mm"], f"must be < {top} ({v[top]:g})")
    return ToFSpec(**v)


def _physics(r: _Reader, raw: Any) -> PhysicsSpec:
    """The [physics] table; the step must be a whole number of nanoseconds."""
    v = r.table(raw, ("physics",), PHYSICS_FIELDS)
    spec = PhysicsSpec(**v)
    if abs(spec.step_ns - spec.step_ms * NS_PER_MS) > 1e-6:
        r.fail(("physics", "step_ms"), spec.step_ms, "must be a whole number of nanoseconds")
    return spec


def _obstacle(r: _Reader, raw: Any, path: Path) -> ObstacleSpec:
    """One [[obstacles]] entry with the keys its kind needs (and no others)."""
    v = r.table(raw, path, OBSTACLE_FIELDS)
    needed = OBSTACLE_KIND_KEYS[v["kind"]]
    for kind, keys in OBSTACLE_KIND_KEYS.items():
        for key in keys:
            if key in needed and v[key] is None:
                r.fail(path + (key,), _REQUIRED, f"required for kind '{v['kind']}'")
            if kind != v["kind"] and key not in needed and key in raw:
                r.fail(path + (key,), raw[key], f"not used by kind '{v['kind']}'")
    if v["kind"] == "cylinder" and "yaw_deg" in raw:
        r.fail(path + ("yaw_deg",), raw["yaw_deg"], "not used by kind 'cylinder'")
    return ObstacleSpec(**{k: (0.0 if val is None else val) for k, val in v.items()})


def _timeline(r: _Reader, raw: Any, duration_ms: float) -> tuple[TimelineEntry, ...]:
    """The [[timeline]] entries: non-decreasing times within the duration, keys per command."""
    entries: list[TimelineEntry] = []
    last = 0.0
    for i, item in enumerate(r.array(raw, ("timeline",))):
        path: Path = ("timeline", i)
        v = r.table(item, path, TIMELINE_FIELDS)
        _check_time(r, path, v["t_ms"], last, duration_ms)
        last = v["t_ms"]
        cmd = v["cmd"]
        for other, keys in COMMAND_KEYS.items():
            for key in keys:
                if other != cmd and key not in COMMAND_KEYS[cmd] and key in item:
                    r.fail(path + (key,), item[key], f"not used by cmd '{cmd}'")
        command: Command
        if cmd == "vector":
            command = VectorCommand(v["long"], v["lat"], v["rot"])
        elif cmd == "control":
            if v["dir"] is None:
                r.fail(path + ("dir",), _REQUIRED, "required for cmd 'control'")
            if v["speed"] is None and v["dir"] != 0:
                r.fail(path + ("speed",), _REQUIRED, "required for cmd 'control' (except Stop)")
            command = ControlCommand(v["dir"], v["speed"] or 0.0)
        elif cmd == "espnow":
            command = _espnow(r, path, item, v)
        elif cmd == "midi":
            command = _midi(r, path, item, v)
        else:
            if v["text"] is None:
                r.fail(path + ("text",), _REQUIRED, f"required for cmd '{cmd}'")
            command = TextCommand(v["text"]) if cmd == "text" else SerialCommand(v["text"])
        entries.append(TimelineEntry(v["t_ms"], command))
    return tuple(entries)


def _midi(r: _Reader, path: Path, item: dict[str, Any], v: dict[str, Any]) -> MidiCommand:
    """One ``cmd = "midi"`` entry: the message kind, its channel and the keys of that kind."""
    kind = v["midi"]
    if kind is None:
        r.fail(path + ("midi",), _REQUIRED, "required for cmd 'midi'")
    if v["channel"] is None:
        r.fail(path + ("channel",), _REQUIRED, "required for cmd 'midi'")
    needed = MIDI_KIND_KEYS[kind]
    allowed = needed + (("value",) if kind == "note_off" else ())
    for key in ("number", "value", "bend"):
        if key in needed and v[key] is None:
            r.fail(path + (key,), _REQUIRED, f"required for midi '{kind}'")
        if key not in allowed and key in item:
            r.fail(path + (key,), item[key], f"not used by midi '{kind}'")
    return MidiCommand(kind, v["channel"], v["number"] or 0, v["value"] or 0, v["bend"] or 0)


def _espnow(r: _Reader, path: Path, item: dict[str, Any], v: dict[str, Any]) -> EspNowMessage:
    """One ``cmd = "espnow"`` entry: msg, the COMMAND sub-type and its keys, MAC, id and key."""
    msg, sub = v["msg"], v["sub"]
    if msg is None:
        r.fail(path + ("msg",), _REQUIRED, "required for cmd 'espnow'")
    if msg != "command" and sub is not None:
        r.fail(path + ("sub",), sub, f"not used by msg '{msg}' (only by 'command')")
    if msg == "command" and sub is None:
        r.fail(path + ("sub",), _REQUIRED, "required for msg 'command'")
    used = ESPNOW_SUB_KEYS.get(sub or "", ())
    for key in (k for keys in ESPNOW_SUB_KEYS.values() for k in keys):
        if key not in used and key in item:
            r.fail(path + (key,), item[key], f"not used by msg '{msg}'"
                   + (f" sub '{sub}'" if sub else ""))
    for key in ("mac", "device_id", "pairing_key"):
        text = v[key]
        digits = 12 if key == "mac" else 16
        hexpart = text.replace(":", "") if key == "mac" and text is not None else text
        if text is not None and (len(hexpart) != digits
                                 or any(c not in "0123456789abcdefABCDEF" for c in hexpart)):
            r.fail(path + (key,), text, f"must be {digits} hex digits")
    args: tuple[float | int, ...] = ()
    if sub == "drive":
        if v["dir"] is None:
            r.fail(path + ("dir",), _REQUIRED, "required for sub 'drive'")
        args = (v["dir"], v["speed"] or 0.0)
    elif sub == "drive_vec":
        args = (v["long"], v["lat"], v["rot"])
    elif sub == "led":
        args = (v["r"], v["g"], v["b"])
    elif sub == "servo":
        args = (v["servo"], v["angle"])
    elif sub == "buzzer":
        args = (v["freq_hz"],)
    elif sub == "read":
        if v["sensor"] is None:
            r.fail(path + ("sensor",), _REQUIRED, "required for sub 'read'")
        args = (ESPNOW_SENSORS.index(v["sensor"]) + 1,)
    return EspNowMessage(msg, sub, args, v["mac"].replace(":", "").lower(), v["device_id"],
                         v["pairing_key"])


def _faults(r: _Reader, raw: Any, duration_ms: float) -> tuple[FaultSpec, ...]:
    """The [[faults]] entries: non-decreasing times within the duration."""
    faults: list[FaultSpec] = []
    last = 0.0
    for i, item in enumerate(r.array(raw, ("faults",))):
        path: Path = ("faults", i)
        v = r.table(item, path, FAULT_FIELDS)
        _check_time(r, path, v["t_ms"], last, duration_ms)
        if v["kind"] == "power_loss" and v["device"] == "bus":
            r.fail(path + ("device",), "bus", "a power_loss fault needs a device: "
                   f"{', '.join(d for d in FAULT_DEVICES if d != 'bus')}")
        last = v["t_ms"]
        faults.append(FaultSpec(**v))
    return tuple(faults)


def _check_time(r: _Reader, path: Path, t_ms: float, last: float, duration_ms: float) -> None:
    """Times must not decrease and must lie within the scenario's duration."""
    if t_ms < last:
        r.fail(path + ("t_ms",), t_ms, f"must not be earlier than the previous entry ({last:g})")
    if t_ms > duration_ms:
        r.fail(path + ("t_ms",), t_ms, f"must be <= duration_ms ({duration_ms:g})")


def _prescan(text: str, source: str) -> None:
    """Before tomllib parses anything: reject arrays or inline tables nested deeper than
    MAX_NESTING and more [[array]] entries than MAX_ENTRIES allows, naming the line (so a
    file with 10^6 obstacles fails at once instead of after minutes of parsing)."""
    counts: dict[str, int] = {}
    for m in _ARRAY_HEADER.finditer(text):
        name = re.sub(r"\s", "", m.group(1))
        counts[name] = counts.get(name, 0) + 1
        most = MAX_ENTRIES.get(name)
        if most is not None and counts[name] > most:
            line = text.count("\n", 0, m.start()) + 1
            raise ScenarioError(f"{source}:{line}: {name} = <more than {most} entries>: at most "
                                f"{most} entries (a bound on the world's construction and the "
                                f"run's work)", key=name, line=line, source=source)
    number = line_deeper_than(text, MAX_NESTING)
    if number is not None:
        raise ScenarioError(f"{source}:{number}: arrays or inline tables nested more than "
                            f"{MAX_NESTING} deep (the schema needs 1)", line=number, source=source)


_ARRAY_HEADER = re.compile(r"^[ \t]*\[\[([A-Za-z0-9_. \t]+)\]\]", re.MULTILINE)


def load_scenario(path: str | FsPath) -> Scenario:
    """Read and validate a scenario file (UTF-8, at most MAX_FILE_BYTES)."""
    p = FsPath(path)
    try:
        size = p.stat().st_size
        if size > MAX_FILE_BYTES:
            raise ScenarioError(f"{p}: {size} bytes: a scenario file may have at most "
                                f"{MAX_FILE_BYTES} bytes", value=size, source=str(p))
        data = p.read_bytes()
    except OSError as exc:
        raise ScenarioError(f"{p}: cannot read the scenario: {exc.strerror or exc}",
                            source=str(p)) from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        bad = data[exc.start:exc.end]
        raise ScenarioError(f"{p}:{line}: not UTF-8 text: byte {bad.hex(' ')} at offset "
                            f"{exc.start} (TOML files are UTF-8)", value=bad, line=line,
                            source=str(p)) from None
    return parse_scenario(text, name=p.stem, source=str(p))


def default_scenario() -> Scenario:
    """The built-in scenario: the firmware arena with its tags and a short drive pattern."""
    text = resources.files("world").joinpath("default_scenario.toml").read_text(encoding="utf-8")
    return parse_scenario(text, name="default", source="default_scenario.toml")
