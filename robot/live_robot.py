"""The robot as its live hosts see it: the assembly plus port 80's and port 81's emulated servers.

``RobotHost(config, sink)`` builds the robot of ``config`` (scenario, seed, profile, fixes, the
LittleFS image from a UI directory) with a :class:`robot.live_net.LiveNet`, the port-80 routes
and the port-81 server task, and applies :class:`HostInput` events: a WebSocket connect, frame
or disconnect, a port-80 request, a port-81 request or its client leaving, each at its virtual
arrival time. Live serving and session replay both drive the robot through this class, so a
replay applies the same inputs at the same points and reproduces the run exactly. What the
robot answers goes to ``sink`` and into the run's digests.
"""

from __future__ import annotations

import base64
import dataclasses
import hashlib
import shutil
import tempfile
from collections.abc import Iterable
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any

from emu.net import Sent
from robot.camera_server import CameraHost, CameraHttpd, CameraRequest
from robot.digests import OutputDigest, serial_digest
from robot.http_routes import HttpReply, Port80
from robot.live_net import HttpRequest, LiveNet
from services.camera_api import HttpResponse

#: what a host can do to the robot
INPUT_KINDS = ("connect", "disconnect", "data", "http", "cam_open", "cam_close")


@dataclass(frozen=True)
class HostInput:
    """One host input: posted when the kernel stood at ``posted_ns``, arriving at ``at_ns``.

    ``data``: a frame (``str`` text, ``bytes`` binary) for ``data``; for ``http`` a dict with
    method, path, body (bytes) and content_type; for ``cam_open`` a dict with method and path.
    """

    posted_ns: int
    at_ns: int
    kind: str
    client: int
    data: Any = None

    def to_json(self) -> dict[str, Any]:
        d: dict[str, Any] = {"posted_ns": self.posted_ns, "at_ns": self.at_ns,
                             "kind": self.kind, "client": self.client}
        v = self.data
        if isinstance(v, str):
            d["text"] = v
        elif isinstance(v, bytes):
            d["b64"] = base64.b64encode(v).decode()
        elif isinstance(v, dict):
            d["req"] = {k: base64.b64encode(x).decode() if isinstance(x, bytes) else x
                        for k, x in sorted(v.items())}
        return d

    @staticmethod
    def from_json(d: dict[str, Any], where: str = "input") -> HostInput:
        try:
            kind = d["kind"]
            if kind not in INPUT_KINDS:
                raise ValueError(f"kind {kind!r} is not one of {', '.join(INPUT_KINDS)}")
            data: Any = None
            if "text" in d:
                data = str(d["text"])
            elif "b64" in d:
                data = base64.b64decode(d["b64"], validate=True)
            elif "req" in d:
                data = dict(d["req"])
                if "body" in data:
                    data["body"] = base64.b64decode(data["body"], validate=True)
            posted, at = int(d["posted_ns"]), int(d["at_ns"])
            if at < posted or posted < 0:
                raise ValueError(f"at_ns {at} before posted_ns {posted} (or negative)")
            return HostInput(posted, at, kind, int(d["client"]), data)
        except (KeyError, TypeError, ValueError) as e:
            what = f"missing key {e}" if isinstance(e, KeyError) else str(e)
            raise ValueError(f"{where}: bad host input: {what}") from None


@dataclass(frozen=True)
class RunConfig:
    """Everything besides the inputs that a session needs to run again."""

    scenario_text: str
    scenario_name: str = "default"
    scenario_source: str = "default_scenario.toml"
    seed: int | None = None
    profile: str | None = None
    fixes: tuple[str, ...] = ()
    ui_dir: str | None = None
    ui_digest: str | None = None

    def to_json(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["fixes"] = list(self.fixes)
        return d

    @staticmethod
    def from_json(d: dict[str, Any]) -> RunConfig:
        names = {f.name for f in dataclasses.fields(RunConfig)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ValueError(f"session header: unknown keys {unknown}")
        if "scenario_text" not in d:
            raise ValueError("session header: missing scenario_text")
        d = dict(d)
        d["fixes"] = tuple(d.get("fixes") or ())
        return RunConfig(**d)


def default_scenario_text() -> str:
    """The built-in scenario's TOML text."""
    return resources.files("world").joinpath("default_scenario.toml").read_text(
        encoding="utf-8")


def ui_digest(ui_dir: str | Path) -> str:
    """sha256 over a UI directory's relative paths and bytes (sorted)."""
    root = Path(ui_dir)
    h = hashlib.sha256()
    for p in sorted(root.rglob("*")):
        if p.is_file():
            h.update(p.relative_to(root).as_posix().encode() + b"\0")
            h.update(p.read_bytes() + b"\0")
    return h.hexdigest()


class HostSink(CameraHost):
    """Where the robot's answers go; the base ignores them (a replay keeps only digests)."""

    def ws_sent(self, s: Sent) -> None:
        """A WebSocket frame the robot sent (``s.client`` None: to every client)."""

    def ws_refused(self, client: int) -> None:
        """A WebSocket connection the chip could not accept."""

    def http_reply(self, req_id: int, reply: HttpReply) -> None:
        """A port-80 reply."""

    def http_refused(self, req_id: int) -> None:
        """A port-80 request the chip could not accept (no server in this boot)."""


class _DigestingSink(HostSink):
    """Feeds the digests, then the real sink."""

    def __init__(self, digest: OutputDigest, sink: HostSink) -> None:
        self.d = digest
        self.sink = sink

    def ws_sent(self, s: Sent) -> None:
        self.d.packet(s)
        self.sink.ws_sent(s)

    def ws_refused(self, client: int) -> None:
        self.d.http("ws_refused", client)
        self.sink.ws_refused(client)

    def http_reply(self, req_id: int, reply: HttpReply) -> None:
        self.d.http("http", req_id, reply.status, reply.headers, reply.body)
        self.sink.http_reply(req_id, reply)

    def http_refused(self, req_id: int) -> None:
        self.d.http("http_refused", req_id)
        self.sink.http_refused(req_id)

    def reply(self, req_id: int, resp: HttpResponse) -> None:
        self.d.http("cam", req_id, resp.status, resp.headers, resp.body)
        self.sink.reply(req_id, resp)

    def stream_head(self, req_id: int, resp: HttpResponse) -> None:
        self.d.http("cam_head", req_id, resp.status, resp.headers)
        self.sink.stream_head(req_id, resp)

    def stream_chunk(self, req_id: int, data: bytes) -> None:
        self.d.http("cam_chunk", req_id, 0, (), data)
        self.sink.stream_chunk(req_id, data)

    def stream_end(self, req_id: int) -> None:
        self.d.http("cam_end", req_id)
        self.sink.stream_end(req_id)

    def refused(self, req_id: int) -> None:
        self.d.http("cam_refused", req_id)
        self.sink.refused(req_id)


@dataclass
class RobotHost:
    """The robot of a RunConfig behind its emulated servers; inputs in, answers to a sink."""

    config: RunConfig
    sink: HostSink = field(default_factory=HostSink)
    monitors: Iterable[Any] = ()
    OUTBOX_KEEP = 2000  # frames kept in net.outbox (the digests cover them all)

    def __post_init__(self) -> None:
        from robot.assembly import build_robot
        from robot.robot_run import parse_fixes
        from world.scenario import parse_scenario

        c = self.config
        scenario = parse_scenario(c.scenario_text, name=c.scenario_name, source=c.scenario_source)
        scenario = replace(scenario, timeline=())  # the live hosts are the host
        self.fs_root = Path(tempfile.mkdtemp(prefix="bugbot-live-littlefs-"))
        if c.ui_dir is not None:
            ui = Path(c.ui_dir)
            if not ui.is_dir():
                raise ValueError(f"--ui {c.ui_dir}: not a directory")
            shutil.copytree(ui, self.fs_root, dirs_exist_ok=True)  # the LittleFS image
        self.digest = OutputDigest()
        self.out = _DigestingSink(self.digest, self.sink)
        fixes = parse_fixes(list(c.fixes)) if c.fixes else None
        try:
            self.robot = build_robot(scenario, seed=c.seed, fixes=fixes,
                                     monitors=list(self.monitors), fs_root=self.fs_root,
                                     profile=c.profile)
        except BaseException:
            shutil.rmtree(self.fs_root, ignore_errors=True)
            raise
        k = self.k = self.robot.kernel
        self.port80 = Port80(self.firmware, self.out.http_reply)
        net = LiveNet(k, self.port80.handle)
        net.on_refused = self._net_refused
        net.listeners.append(self._on_sent)
        k.hw["net"] = net
        self.robot.net = net
        self.net = net
        self.camera = CameraHttpd(k, self.firmware, self.out)
        self.inputs = 0

    # ---- the robot ---------------------------------------------------------------------
    def firmware(self) -> Any:
        """This boot's Firmware object (None before setup() built it)."""
        return getattr(self.robot.app, "firmware", None)

    @property
    def now_ns(self) -> int:
        return int(self.k.now_ns)

    def run_to(self, t_ns: int) -> None:
        """Run the robot to virtual time ``t_ns`` (the first call boots it)."""
        if self.k.ended:
            return
        if t_ns > self.k.now_ns or not self.k._booted:
            self.robot.run(until_ms=t_ns / 1e6)

    def apply(self, inp: HostInput) -> None:
        """Post one input (the kernel stands at ``inp.posted_ns``)."""
        self.inputs += 1
        kind, at = inp.kind, inp.at_ns
        if kind in ("connect", "disconnect", "data"):
            self.net.post_at(at, kind, inp.client, inp.data)
        elif kind == "http":
            d = inp.data
            req = HttpRequest(inp.client, d["method"], d["path"], d.get("body", b""),
                              d.get("content_type", ""))
            self.net.post_at(at, "http", inp.client, req)
        elif kind == "cam_open":
            d = inp.data
            self.k.call_at(at, self.camera.arrive,
                           CameraRequest(inp.client, d["method"], d["path"]), waker=True)
        elif kind == "cam_close":
            self.k.call_at(at, self.camera.close, inp.client)
        else:
            raise ValueError(f"unknown host input kind {kind!r}")

    def _on_sent(self, s: Sent) -> None:
        self.out.ws_sent(s)
        box = self.net.outbox
        if len(box) > 2 * self.OUTBOX_KEEP:
            del box[:-self.OUTBOX_KEEP]

    def _net_refused(self, kind: str, client: int, data: Any) -> None:
        if kind == "http":
            self.out.http_refused(data.req_id)
        else:
            self.out.ws_refused(client)

    # ---- results -----------------------------------------------------------------------
    def results(self) -> dict[str, Any]:
        """What a replay must reproduce: the event hash and the digests."""
        k = self.k
        return {"end_ns": self.now_ns, "event_hash": k.event_hash(),
                "serial_sha256": serial_digest(k), "serial_lines": len(k.log),
                "packets_sha256": self.digest.packets_sha256(),
                "packets": self.digest.n_packets, "http_sha256": self.digest.http_sha256(),
                "http_events": self.digest.n_http, "boots": k.boot_count + 1,
                "findings": len(k.findings), "inputs": self.inputs}

    def truth(self) -> dict[str, float]:
        """The world's true pose at its last step (the end of the last slice, or later)."""
        import math
        w = self.robot.world  # as of the last physics step: reading must not step it
        p = w.pose()
        return {"t_ms": w.clock.t_ns / 1e6, "x_mm": p.x_mm, "y_mm": p.y_mm,
                "yaw_deg": math.degrees(p.yaw_rad)}

    def close(self) -> None:
        """End the tasks and remove the LittleFS directory."""
        try:
            self.robot.close()
        finally:
            shutil.rmtree(self.fs_root, ignore_errors=True)
