"""WebSocket text: host->robot commands (WebWS.cpp:6-28, main.cpp:750-792, ActuatorService.cpp:5-39,
133-170) and robot->host status JSON (WiFiService.cpp:228-237, CalibService.cpp:58-113).

Host text is matched by substring, never by a JSON parser, so any text is accepted; the parse
here follows the firmware's dispatch order exactly and returns one typed command.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

from services.config.c_numbers import scan_float, scan_long
from services.net.rejection import Rejected, RejectReason

VECTOR_KEYS: tuple[tuple[str, ...], ...] = (
    ("longitudinal", "long", "log", "vx"),
    ("lateral", "lat", "vy"),
    ("rotational", "rot", "omega"),
)
"""Alias keys per axis, tried in order (plain, unquoted substring search)."""

CV_CONSUMERS = ("apriltag", "blob", "contour", "tinyml", "face", "none")
"""Consumer names for "cv", in the order they are looked for (the first one present wins)."""

MOTION_BOOL_KEYS = ("field_centric", "heading_hold_enabled")
ACTUATOR_SKIP = " \t\""


@dataclass(frozen=True)
class TextVector:
    """A drive vector from text (missing axes = 0); applied even while a sleep entry runs."""

    longitudinal: float
    lateral: float
    rotational: float
    keys: tuple[str | None, str | None, str | None]  # alias that produced each axis


@dataclass(frozen=True)
class TextCalibrate:
    """`"cmd"` + `"calibrate"`: start (chime plays even if running) or cancel."""

    cancel: bool


@dataclass(frozen=True)
class TextCmdIgnored:
    """Any other `"cmd"` message (reset_pose, start_loc_sweep, ...): a no-op."""

    text: str


@dataclass(frozen=True)
class TextCamera:
    """`"camera"` message: power "on"/"off"/None, then consumer (only with a `"cv"` key)."""

    power: str | None
    consumer: str | None


@dataclass(frozen=True)
class TextSettings:
    """Motion booleans and actuator values; None = not in the message. Values are raw."""

    field_centric: bool | None = None
    heading_hold_enabled: bool | None = None
    servo1: float | None = None  # ActuatorService clamps 0..180, whole degrees
    servo2: float | None = None
    buzzer: int | None = None  # <= 0 -> off
    led: tuple[int, int, int] | None = None  # each clamped 0..255 by ActuatorService


TextCommand = TextVector | TextCalibrate | TextCmdIgnored | TextCamera | TextSettings


def _axis(text: str, aliases: tuple[str, ...]) -> tuple[float, str] | None:
    for key in aliases:
        at = text.find(key)
        if at < 0:
            continue
        colon = text.find(":", at + len(key))
        if colon < 0:
            continue
        scan = scan_float(text, colon + 1)
        if scan.converted:
            return float(scan.value), key
    return None


def parse_text_vector(text: str) -> TextVector | None:
    """Motion-vector detection: a vector if at least one axis yields a number."""
    found = [_axis(text, aliases) for aliases in VECTOR_KEYS]
    if not any(found):
        return None
    vals = [f[0] if f else 0.0 for f in found]
    keys = tuple(f[1] if f else None for f in found)
    return TextVector(vals[0], vals[1], vals[2], keys)  # type: ignore[arg-type]


def _motion_bool(text: str, key: str) -> bool | None:
    at = text.find(f'"{key}"')
    if at < 0:
        return None
    i = at + len(key) + 2
    if text[i:i + 1] != ":":
        return None
    i += 1
    while text[i:i + 1] == " ":
        i += 1
    rest = text[i:]
    return True if rest.startswith("true") else False if rest.startswith("false") else None


def _actuator_value(text: str, key: str, integer: bool) -> float | int | None:
    at = text.find(f'"{key}"')
    if at < 0:
        return None
    colon = text.find(":", at + len(key) + 2)
    if colon < 0:
        return None
    i = colon + 1
    while i < len(text) and text[i] in ACTUATOR_SKIP:
        i += 1
    return int(scan_long(text, i).value) if integer else float(scan_float(text, i).value)


def parse_settings(text: str) -> TextSettings:
    """The two motion booleans and the actuator keys (ActuatorService::handleWsText's parse)."""
    r, g, b = (_actuator_value(text, c, True) for c in "rgb")
    led = (int(r), int(g), int(b)) if r is not None and g is not None and b is not None else None
    servo1 = _actuator_value(text, "servo1", False)
    servo2 = _actuator_value(text, "servo2", False)
    buzzer = _actuator_value(text, "buzzer", True)
    return TextSettings(
        field_centric=_motion_bool(text, "field_centric"),
        heading_hold_enabled=_motion_bool(text, "heading_hold_enabled"),
        servo1=None if servo1 is None else float(servo1),
        servo2=None if servo2 is None else float(servo2),
        buzzer=None if buzzer is None else int(buzzer),
        led=led,
    )


def parse_text_command(text: str) -> TextCommand | Rejected:
    """Dispatch a host text message as main.cpp does; NUL ends the text."""
    text = text.split("\x00", 1)[0]
    if not text:
        return Rejected(RejectReason.EMPTY, "empty text")
    vector = parse_text_vector(text)
    if vector is not None:
        return vector
    if '"cmd"' in text:
        if '"calibrate"' in text:
            return TextCalibrate(cancel="cancel" in text)
        return TextCmdIgnored(text)
    if '"camera"' in text:
        power = "on" if '"on"' in text else "off" if '"off"' in text else None
        consumer = None
        if '"cv"' in text:
            consumer = next((c for c in CV_CONSUMERS if f'"{c}"' in text), None)
        return TextCamera(power, consumer)
    settings = parse_settings(text)
    if settings == TextSettings():
        return Rejected(RejectReason.UNRECOGNISED_TEXT, "no known key in text")
    return settings


# Host -> robot text builders (what the shipped clients send).

def _num(x: float) -> str:
    return json.dumps(float(x)) if not float(x).is_integer() else str(int(x))


def text_vector(longitudinal: float, lateral: float, rotational: float) -> str:
    """The on-board UI's drive message {"log":L,"lat":A,"rot":R}."""
    return f'{{"log":{_num(longitudinal)},"lat":{_num(lateral)},"rot":{_num(rotational)}}}'


def text_calibrate(cancel: bool = False) -> str:
    """Start or cancel calibration."""
    return '{"cmd":"calibrate","cancel":true}' if cancel else '{"cmd":"calibrate"}'


def text_camera(on: bool, cv: str | None = None) -> str:
    """Camera on/off, optionally selecting a CV consumer."""
    power = '"on"' if on else '"off"'
    return f'{{"camera":{power}' + (f',"cv":"{cv}"' if cv else "") + "}"


def text_motion_flags(field_centric: bool, heading_hold_enabled: bool) -> str:
    """The FC button message."""
    fc, hh = ("true" if v else "false" for v in (field_centric, heading_hold_enabled))
    return f'{{"field_centric":{fc},"heading_hold_enabled":{hh}}}'


def text_servo(index: int, deg: float) -> str:
    """{"servo1":deg} or {"servo2":deg}."""
    return f'{{"servo{index}":{_num(deg)}}}'


def text_buzzer(hz: int) -> str:
    """{"buzzer":hz}; 0 turns it off."""
    return f'{{"buzzer":{int(hz)}}}'


def text_led(r: int, g: int, b: int) -> str:
    """{"led":{"r":..,"g":..,"b":..}}."""
    return f'{{"led":{{"r":{int(r)},"g":{int(g)},"b":{int(b)}}}}}'


# Robot -> host text.

CALIB_PHASES: tuple[tuple[str, int], ...] = (
    ("waiting_tag", 0), ("forward", 5), ("forward", 10), ("forward", 20), ("returning", 30),
    ("rotation", 40), ("rotation", 45), ("rotation_return", 55), ("lateral", 65),
    ("lateral", 70), ("lateral_return", 80),
)
"""Calibration status (phase, progress) in the order a successful run sends them."""


@dataclass(frozen=True)
class BatteryText:
    """{"battery_volts":V}, every 10 s from net_tx."""

    volts: float

    def encode(self) -> str:
        """V with 2 decimals."""
        return f'{{"battery_volts":{self.volts:.2f}}}'


@dataclass(frozen=True)
class CalibStatus:
    """{"calib_status":...}: running (phase, progress), done (k values), error (msg), idle."""

    status: str
    phase: str | None = None
    progress: int | None = None
    k_lin_fwd: float | None = None
    k_lin_lat: float | None = None
    k_rot: float | None = None
    msg: str | None = None

    def encode(self) -> str:
        """The firmware's text (k values with 1, 1, 4 decimals; msg inserted unescaped)."""
        if self.status == "running":
            return (f'{{"calib_status":"running","phase":"{self.phase}",'
                    f'"progress":{int(self.progress or 0)}}}')
        if self.status == "done":
            return (f'{{"calib_status":"done","k_lin_fwd":{self.k_lin_fwd:.1f},'
                    f'"k_lin_lat":{self.k_lin_lat:.1f},"k_rot":{self.k_rot:.4f}}}')
        if self.status == "error":
            return f'{{"calib_status":"error","msg":"{self.msg}"}}'
        return '{"calib_status":"idle"}'


RobotText = BatteryText | CalibStatus


def decode_robot_text(text: str) -> RobotText | Rejected:
    """Parse a robot->host text frame (as the on-board UI's JSON.parse would)."""
    try:
        obj = json.loads(text)
    except (ValueError, RecursionError) as exc:
        return Rejected(RejectReason.BAD_JSON, str(exc))
    if not isinstance(obj, dict):
        return Rejected(RejectReason.UNRECOGNISED_TEXT, "not a JSON object")
    if isinstance(obj.get("battery_volts"), int | float):
        return BatteryText(float(obj["battery_volts"]))
    status = obj.get("calib_status")
    if isinstance(status, str):
        def num(key: str) -> float | None:
            v = obj.get(key)
            return float(v) if isinstance(v, int | float) else None
        progress = obj.get("progress")
        return CalibStatus(status, obj.get("phase"),
                           int(progress) if isinstance(progress, int | float) else None,
                           num("k_lin_fwd"), num("k_lin_lat"), num("k_rot"), obj.get("msg"))
    return Rejected(RejectReason.UNRECOGNISED_TEXT, "no battery_volts or calib_status")
