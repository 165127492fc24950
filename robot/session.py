"""Sessions: every host input of a live run with its virtual arrival time, and their exact replay.

A session file is JSON lines: a header (format, version, the :class:`RunConfig`: scenario text,
seed, profile, fixes, the UI directory and its digest), then in order the virtual times the
live server ran the robot to (``{"runs": [...]}``, batched) and one line per :class:`HostInput`
as it was posted, and an end line with what the run produced (end time, event hash, Serial,
packet and HTTP digests). The slices are recorded because the run is the same only for the same
slicing (the world is stepped to each slice's end, and camera pixels are rendered lazily from
it). Lines are flushed as they are written, so a killed server leaves a session that replays up
to its last line. :func:`replay_session` rebuilds the robot, makes the same run calls and posts
the same inputs in the same order, and compares.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

from robot.live_robot import HostInput, HostSink, RobotHost, RunConfig, ui_digest

CODE_PACKAGES = ("emu", "devices", "world", "services", "robot")
FORMAT = "bugbot-session"
VERSION = 1
RUNS_PER_LINE = 250
COMPARED = ("end_ns", "event_hash", "serial_sha256", "packets_sha256", "http_sha256")


def code_digest() -> str:
    """sha256 over the emulator's Python sources (a replay by other code may differ)."""
    import hashlib
    root = Path(__file__).resolve().parent.parent
    h = hashlib.sha256()
    for pkg in CODE_PACKAGES:
        for f in sorted((root / pkg).rglob("*.py")):
            h.update(f.relative_to(root).as_posix().encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()


class SessionWriter:
    """Writes a session file as the live run goes."""

    def __init__(self, path: str | Path, config: RunConfig) -> None:
        self.path = Path(path)
        self._f: TextIO | None = open(self.path, "w", encoding="utf-8")  # noqa: SIM115
        self._line({"format": FORMAT, "version": VERSION, "config": config.to_json(),
                    "code": code_digest()})
        self.inputs = 0
        self._runs: list[int] = []

    def _line(self, obj: dict[str, Any]) -> None:
        assert self._f is not None
        self._f.write(json.dumps(obj, sort_keys=True, separators=(",", ":")) + "\n")
        self._f.flush()

    def run(self, t_ns: int) -> None:
        """The server ran the robot to ``t_ns``."""
        self._runs.append(int(t_ns))
        if len(self._runs) >= RUNS_PER_LINE:
            self._flush_runs()

    def _flush_runs(self) -> None:
        if self._runs and self._f is not None:
            self._line({"runs": self._runs})
        self._runs = []

    def write(self, inp: HostInput) -> None:
        """One input, as it is posted."""
        if self._f is not None:
            self._flush_runs()
            self._line({"input": inp.to_json()})
            self.inputs += 1

    def close(self, results: dict[str, Any]) -> None:
        """The end line; the file is complete."""
        if self._f is not None:
            self._flush_runs()
            self._line({"end": results})
            self._f.close()
            self._f = None


@dataclass(frozen=True)
class Session:
    """A loaded session."""

    config: RunConfig
    steps: tuple[int | HostInput, ...]  # run-to times and inputs, in the live order
    end: dict[str, Any] | None
    code: str | None = None  # code_digest() of the recording emulator

    @property
    def inputs(self) -> tuple[HostInput, ...]:
        return tuple(s for s in self.steps if isinstance(s, HostInput))


def load_session(path: str | Path) -> Session:
    """Read and check a session file; a bad one raises ValueError naming the line."""
    p = Path(path)
    try:
        lines = p.read_text(encoding="utf-8").splitlines()
    except OSError as e:
        raise ValueError(f"{p}: cannot read the session: {e.strerror or e}") from None
    except UnicodeDecodeError as e:
        raise ValueError(f"{p}: not a UTF-8 session file ({e})") from None
    if not lines:
        raise ValueError(f"{p}: empty file, not a session")
    objs: list[dict[str, Any]] = []
    for i, line in enumerate(lines, 1):
        try:
            obj = json.loads(line)
        except json.JSONDecodeError as e:
            if i == len(lines):
                break  # a half-written last line of a killed server: ignore it
            raise ValueError(f"{p}:{i}: not JSON: {e.msg}") from None
        if not isinstance(obj, dict):
            raise ValueError(f"{p}:{i}: expected a JSON object")
        objs.append(obj)
    head = objs[0]
    if head.get("format") != FORMAT:
        raise ValueError(f"{p}:1: not a {FORMAT} file (format {head.get('format')!r})")
    if head.get("version") != VERSION:
        raise ValueError(f"{p}:1: session version {head.get('version')!r}; this emulator "
                         f"reads version {VERSION}")
    try:
        config = RunConfig.from_json(head["config"])
    except (KeyError, TypeError, ValueError) as e:
        raise ValueError(f"{p}:1: bad session header: {e}") from None
    steps: list[int | HostInput] = []
    end = None
    last = 0
    for i, obj in enumerate(objs[1:], 2):
        if "runs" in obj and end is None:
            runs = obj["runs"]
            if not isinstance(runs, list) or not all(type(t) is int for t in runs):
                raise ValueError(f"{p}:{i}: runs must be a list of whole nanoseconds")
            for t in runs:
                if t < last:
                    raise ValueError(f"{p}:{i}: run to {t} ns goes back in time (was {last})")
                last = t
                steps.append(t)
        elif "input" in obj and end is None:
            inp = HostInput.from_json(obj["input"], where=f"{p}:{i}")
            if inp.posted_ns < last:
                raise ValueError(f"{p}:{i}: posted_ns {inp.posted_ns} goes back in time "
                                 f"(the robot stood at {last})")
            last = inp.posted_ns
            steps.append(inp)
        elif "end" in obj and end is None:
            end = dict(obj["end"])
        else:
            raise ValueError(f"{p}:{i}: expected an input or the end line, got keys "
                             f"{sorted(obj)}")
    code = head.get("code")
    return Session(config, tuple(steps), end, code if isinstance(code, str) else None)


@dataclass
class ReplayResult:
    """What a replay produced and how it compares with the recording."""

    results: dict[str, Any]
    recorded: dict[str, Any] | None
    host: RobotHost | None = None

    @property
    def mismatches(self) -> list[str]:
        if self.recorded is None:
            return []
        return [k for k in COMPARED if self.recorded.get(k) != self.results.get(k)]

    @property
    def matches(self) -> bool:
        return self.recorded is not None and not self.mismatches


def replay_session(session: Session, *, ui_dir: str | None = None,
                   monitors: Iterable[Any] = (), sink: HostSink | None = None,
                   keep: bool = False) -> ReplayResult:
    """Rerun ``session`` offline as fast as it can; ``keep``: leave the robot open in the result."""
    config = session.config
    if ui_dir is not None:
        from dataclasses import replace
        config = replace(config, ui_dir=ui_dir)
    if config.ui_dir is not None:
        if not Path(config.ui_dir).is_dir():
            raise ValueError(f"the session served the UI directory {config.ui_dir}, which is "
                             f"not there: give its copy with --ui DIR")
        if session.config.ui_digest and ui_digest(config.ui_dir) != session.config.ui_digest:
            raise ValueError(f"the UI directory {config.ui_dir} differs from the one the session "
                             f"served (digest {session.config.ui_digest[:12]}...): a replay "
                             f"needs the same LittleFS image")
    host = RobotHost(config, sink if sink is not None else HostSink(), monitors)
    try:
        host.run_to(0)
        for step in session.steps:
            if isinstance(step, HostInput):
                host.run_to(step.posted_ns)  # a no-op when the runs already got there
                host.apply(step)
            else:
                host.run_to(step)
        if session.end is not None:
            host.run_to(int(session.end["end_ns"]))
        res = host.results()
    finally:
        if not keep:
            host.close()
    return ReplayResult(res, session.end, host if keep else None)
