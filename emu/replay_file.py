"""The replay file's schema: `check_replay(d)` validates a decoded file before anything runs.

A replay file is JSON written by `Replay.save`. Every field is checked for its type and range,
so a hand-edited or damaged file is a `ReplayFileError` naming the field and its value, not a
traceback or a run that never ends (`until_ms` must be a finite time). A replay file names a
program and a check that replay imports and runs: treat it like code.
"""

from __future__ import annotations

import json
import math
import os
from typing import Any

MAX_UNTIL_MS = 3_600_000.0  # one hour of virtual time, as the command line's limit
MAX_FILE_BYTES = 256 * 1024 * 1024
SEVERITIES = ("warning", "error", "failure")
ACCEPT_KEYS = ("kind", "site", "message")


class ReplayFileError(ValueError):
    """A replay file is malformed; the message names the field and its value."""

    def __init__(self, field: str, value: Any, problem: str) -> None:
        shown = _shown(value)
        super().__init__(f"{field} = {shown}: {problem}" if field else f"{shown}: {problem}")
        self.field, self.value = field, value


def _shown(value: Any, most: int = 60) -> str:
    try:
        text = json.dumps(value)
    except (TypeError, ValueError, RecursionError):
        text = f"<{type(value).__name__}>"
    return text if len(text) <= most else text[: most - 3] + "..."


def _int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _str_or_none(d: dict[str, Any], key: str, *, empty: bool = True) -> None:
    v = d.get(key)
    if v is not None and not (isinstance(v, str) and (empty or v)):
        raise ReplayFileError(key, v, "must be a string or null" if empty
                              else "must be a non-empty string or null")


def _int_in(d: dict[str, Any], key: str, lo: int, hi: int | None, *, null: bool = False) -> None:
    if key not in d or (null and d[key] is None):
        return
    v = d[key]
    if not _int(v) or v < lo or (hi is not None and v > hi):
        top = "" if hi is None else f", {hi}"
        raise ReplayFileError(key, v, f"must be an integer in [{lo}{top}]"
                              + (" or null" if null else ""))


def _accept_list(field: str, v: Any) -> None:
    if not isinstance(v, list):
        raise ReplayFileError(field, v, "must be a list of {kind, site, message} objects")
    for i, a in enumerate(v):
        if not isinstance(a, dict) or not set(a) <= set(ACCEPT_KEYS) or \
                not all(isinstance(x, str) for x in a.values()):
            raise ReplayFileError(f"{field}[{i}]", a, "must be an object with string fields "
                                  f"{', '.join(ACCEPT_KEYS)}")


def _finding(v: Any) -> None:
    if v is None:
        return
    if not isinstance(v, dict):
        raise ReplayFileError("finding", v, "must be an object or null")
    if not isinstance(v.get("kind"), str) or not v["kind"]:
        raise ReplayFileError("finding.kind", v.get("kind"), "must be a non-empty string")
    for key in ("message", "task", "severity"):
        if key in v and v[key] is not None and not isinstance(v[key], str):
            raise ReplayFileError(f"finding.{key}", v[key], "must be a string")
    if "severity" in v and v["severity"] not in SEVERITIES:
        raise ReplayFileError("finding.severity", v["severity"],
                              f"must be one of {', '.join(SEVERITIES)}")
    for key in ("time_ns", "core"):
        if key in v and v[key] is not None and not _int(v[key]):
            raise ReplayFileError(f"finding.{key}", v[key], "must be an integer")
    for key in ("tasks", "sites"):
        if key in v and not (isinstance(v[key], list) and all(isinstance(x, str)
                                                               for x in v[key])):
            raise ReplayFileError(f"finding.{key}", v[key], "must be a list of strings")


def _detectors(v: Any) -> None:
    from emu.detectors import DETECTORS, from_config
    if v is None:
        return
    if not isinstance(v, dict):
        raise ReplayFileError("detectors", v, "must be an object (a detector set's config) "
                              "or null")
    dets = v.get("detectors", {})
    if not isinstance(dets, dict):
        raise ReplayFileError("detectors.detectors", dets, "must be an object: name -> options")
    for name, opts in dets.items():
        if name not in DETECTORS:
            raise ReplayFileError("detectors.detectors", name,
                                  f"unknown detector (known: {', '.join(DETECTORS)})")
        if not isinstance(opts, dict):
            raise ReplayFileError(f"detectors.detectors.{name}", opts, "must be an object")
    _accept_list("detectors.accept", v.get("accept", []))
    if v.get("stop", "error") not in SEVERITIES:
        raise ReplayFileError("detectors.stop", v.get("stop"),
                              f"must be one of {', '.join(SEVERITIES)}")
    try:
        from_config(v)
    except (TypeError, ValueError) as e:
        raise ReplayFileError("detectors", v, f"cannot be built: {e}") from None


def check_replay(d: Any, fmt: str, version: int) -> None:
    """Raise ReplayFileError unless `d` is a valid replay file of format `fmt`, versions 1..N."""
    if not isinstance(d, dict):
        raise ReplayFileError("", d, "a replay file must be a JSON object")
    if d.get("format") != fmt:
        raise ReplayFileError("format", d.get("format"),
                              f"not a bugbot replay file (expected {fmt!r})")
    v = d.get("version")
    if not _int(v) or not 1 <= v <= version:
        raise ReplayFileError("version", v, f"this emulator reads versions 1..{version}")
    _str_or_none(d, "program", empty=False)
    _str_or_none(d, "root")
    _str_or_none(d, "check", empty=False)
    _str_or_none(d, "event_hash")
    _str_or_none(d, "strategy")
    _int_in(d, "seed", 0, None)
    _int_in(d, "max_delay_us", 0, 10**9)
    _int_in(d, "runs", 0, None, null=True)
    until = d.get("until_ms", 1000.0)
    if isinstance(until, bool) or not isinstance(until, int | float) or \
            not math.isfinite(until) or not 0 < until <= MAX_UNTIL_MS:
        raise ReplayFileError("until_ms", until, f"must be a number of ms in (0, "
                              f"{MAX_UNTIL_MS:.0f}]: a replay runs for a finite time")
    if d.get("fail_on", "error") not in SEVERITIES:
        raise ReplayFileError("fail_on", d.get("fail_on"), f"must be one of "
                              f"{', '.join(SEVERITIES)}")
    _accept_list("accept", d.get("accept", []))
    _finding(d.get("finding"))
    _detectors(d.get("detectors"))
    check_log(d.get("log"), v)


def check_log(log: Any, version: int) -> None:
    """Raise ReplayFileError unless ``log`` is a version-``version`` choice log: version 1
    ``[index, kind, answer]`` (global indices), version 2 ``[actor, kind, n, answer]`` (stable
    points: the actor's own n-th choice of the kind, each point at most once)."""
    from emu.choice import CHOICE_KINDS
    if version == 1:
        shape = "[index >= 0, kind, answer >= 0]"
    else:
        shape = "[actor, kind, n >= 0, answer >= 1]"
    if not isinstance(log, list):
        raise ReplayFileError("log", log, f"must be a list of {shape} entries")
    seen: set[tuple[str, str, int]] = set()
    for i, e in enumerate(log):
        if version == 1:
            ok = (isinstance(e, list) and len(e) == 3 and _int(e[0]) and e[0] >= 0 and
                  isinstance(e[1], str) and _int(e[2]) and e[2] >= 0)
        else:
            ok = (isinstance(e, list) and len(e) == 4 and isinstance(e[0], str) and e[0] and
                  isinstance(e[1], str) and _int(e[2]) and e[2] >= 0 and _int(e[3]) and
                  e[3] >= 1)
        if not ok:
            raise ReplayFileError(f"log[{i}]", e, f"must be {shape}")
        if version >= 2:
            if e[1] not in CHOICE_KINDS:
                raise ReplayFileError(f"log[{i}]", e, f"unknown kind {e[1]!r} (known: "
                                      f"{', '.join(CHOICE_KINDS)})")
            key = (e[0], e[1], e[2])
            if key in seen:
                raise ReplayFileError(f"log[{i}]", e, "names a choice point already answered")
            seen.add(key)


def read_replay_json(path: str | os.PathLike[str]) -> Any:
    """The decoded JSON of a replay file; ReplayFileError for unreadable, huge or bad JSON."""
    p = os.fspath(path)
    size = os.path.getsize(p)
    if size > MAX_FILE_BYTES:
        raise ReplayFileError("", f"{size} bytes", f"a replay file has at most "
                              f"{MAX_FILE_BYTES} bytes")
    with open(p, "rb") as f:
        data = f.read()
    try:
        return json.loads(data.decode("utf-8"))
    except UnicodeDecodeError as e:
        raise ReplayFileError("", data[e.start:e.end].hex(), f"not UTF-8 at byte {e.start}") \
            from None
    except json.JSONDecodeError as e:
        raise ReplayFileError("", e.msg, f"not JSON (line {e.lineno}, column {e.colno})") \
            from None
    except RecursionError:
        raise ReplayFileError("", "<nested>", "JSON nested too deeply") from None
