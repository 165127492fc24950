"""The seed's thread-safety table as data: each shared resource, how to watch it, how to stress it.

Each row names the resource, the shared cells (by name prefix) and finding kinds that concern
it, the default-scenario target and a stress target. ``row_check(name)`` is the check of a robot
race test: it fails when any finding of the run touches the row's resource (the detectors run
with ``stop="never"`` so every finding of the window is collected). Two probes make a library's
hidden state visible to the race detectors, as a test bench would: every I2C transaction and
every WebSocket send writes a probe cell, so a transaction or send that no lock orders against
another task's shows as a data race.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from emu.hooks import Monitor
from emu.shared import Shared
from robot.robot_explore import RobotTarget
from tests.races.robot_rigs import grid_reader_rig, pose_writer_rig

SCENARIOS = Path(__file__).resolve().parent / "scenarios"
#: finding kinds that say a resource's protection does not hold
SAFETY_KINDS = ("race", "atomicity", "lockset", "lockdep", "deadlock", "bus_conflict")
I2C_PROBE = "I2C.bus.transaction"
WS_PROBE = "AsyncWebSocket.send"


def _probe_i2c(robot: Any) -> None:
    """Every I2C transaction writes the probe cell (what g_i2cMutex is meant to serialise)."""
    bus = robot.bus
    cell = Shared(I2C_PROBE, 0)
    inner = bus.transfer

    def transfer(*a: Any, **kw: Any) -> Any:
        cell.set(cell.peek() + 1)
        return inner(*a, **kw)
    bus.transfer = transfer


def _probe_ws(robot: Any) -> None:
    """Every WebSocket send (binaryAll or textAll) writes the probe cell (sendMtx_'s job)."""
    net = robot.net
    cell = Shared(WS_PROBE, 0)
    inner = net.send

    def send(*a: Any, **kw: Any) -> Any:
        cell.set(cell.peek() + 1)
        return inner(*a, **kw)
    net.send = send


def i2c_probe_rig(robot: Any) -> None:
    """The I2C bus probe."""
    _probe_i2c(robot)


def ws_probe_rig(robot: Any) -> None:
    """The WebSocket send probe."""
    _probe_ws(robot)


def pose_writer_probe_rig(robot: Any) -> None:
    """PoseBus's second writer (the PoseService stand-in of robot_rigs)."""
    pose_writer_rig(robot)


@dataclass(frozen=True)
class Row:
    """One row of the thread-safety table and how a robot race test checks it."""

    name: str
    resource: str
    protection: str
    cells: tuple[str, ...]
    default: RobotTarget | None
    stress: RobotTarget | None
    stress_what: str = ""
    messages: tuple[str, ...] = ()
    not_checked: str = ""
    #: the same row on the seed profile (the seed's PoseService, LidarProjector, OccupancyMap)
    seed: RobotTarget | None = None
    #: target label -> (finding kind, hazard) where the exploration refutes the row
    refuted: dict[str, tuple[str, str]] = field(default_factory=dict)

    def findings(self, robot: Any) -> list[Any]:
        """The run's findings that concern this row's resource."""
        out = []
        for f in robot.kernel.findings:
            if f.kind not in SAFETY_KINDS and f.severity != "failure":
                continue
            text = f.message
            if f.severity == "failure" or any(c in text for c in self.cells) or \
                    any(m in text for m in self.messages):
                out.append(f)
        return out


def check_posebus(robot: Any) -> None:
    _check("posebus", robot)


def check_i2c(robot: Any) -> None:
    _check("i2c", robot)


def check_lidar_grid(robot: Any) -> None:
    _check("lidar_grid", robot)


def check_calib_tags(robot: Any) -> None:
    _check("calib_tags", robot)


def check_calib_tags_default(robot: Any) -> None:
    """The default scenario runs no calibration: only loopTask polls the tag slot (one user)."""
    _check("calib_tags", robot, min_users=1)


def check_ws_send(robot: Any) -> None:
    _check("ws_send", robot)


def check_pose_tags(robot: Any) -> None:
    _check("pose_tags", robot)


ROW_CHECKS = {"posebus": check_posebus, "i2c": check_i2c, "lidar_grid": check_lidar_grid,
              "calib_tags": check_calib_tags, "ws_send": check_ws_send,
              "pose_tags": check_pose_tags}


class Coverage(Monitor):
    """Which actors touched a row's cells in the window (so "no finding" is not vacuous)."""

    def __init__(self, prefixes: tuple[str, ...]) -> None:
        self.prefixes = prefixes
        self.users: dict[str, set[str]] = {}

    def on_start(self, kernel: Any) -> None:
        self.users = {}
        kernel.hw["coverage"] = self.users

    def access(self, t_ns: int, actor: Any, cell: Any, write: bool, site: str) -> None:
        if actor is None:
            return
        name = getattr(cell, "name", "")
        for p in self.prefixes:
            if name.startswith(p):
                self.users.setdefault(("w:" if write else "r:") + p, set()).add(actor.name)


def users(robot: Any) -> dict[str, set[str]]:
    """The Coverage record of a finished window: "r:"/"w:" + cell prefix -> actor names."""
    return robot.kernel.hw.get("coverage", {})


def _check(name: str, robot: Any, min_users: int = 2) -> None:
    row = ROWS[name]
    fs = row.findings(robot)
    assert not fs, f"{len(fs)} finding(s) on {row.resource}: " + \
        "; ".join(str(f).splitlines()[0][:300] for f in fs[:3])
    who = set().union(*users(robot).values()) if users(robot) else set()
    assert len(who) >= min_users, (f"vacuous: {row.resource} was used by "
                                   f"{sorted(who) or 'nobody'} in the window, not by "
                                   f"{min_users} actors")


def _coverage(name: str) -> Any:
    def make() -> Coverage:
        return Coverage(ROWS[name].cells)
    make.__qualname__ = f"coverage_{name}"
    return make


_COVERAGE: dict[str, Any] = {}


def _row_target(name: str, rig: Any = None, fixes: tuple[str, ...] = (),
                scenario: str | None = None, check: Any = None,
                profile: str = "shipped") -> RobotTarget:
    cov = _COVERAGE.setdefault(name, _coverage(name))
    return RobotTarget(scenario=scenario, fixes=fixes, after_ms=4800.0, window_ms=500.0,
                       rig=rig, check=check or ROW_CHECKS[name], monitors=(cov,),
                       profile=profile)


CALIBRATE = str(SCENARIOS / "calibrate.toml")
#: the rows' default and stress targets explore the public main.cpp's build ("shipped": the
#: rigs stand in for the seed's PoseService and LidarProjector); the "seed" targets run the
#: seed profile, where the ported PoseService and LidarProjector are the second users

ROWS: dict[str, Row] = {
    "posebus": Row(
        "posebus", "PoseBus (Pose2D)", "portENTER_CRITICAL", ("PoseBus.",),
        _row_target("posebus", fixes=("h2",)),
        _row_target("posebus", pose_writer_probe_rig, ("h2",)),
        "fix h2 (odom publishes from the start) and a second writer as PoseService would be "
        "(core 1, priority 2, get -> overwrite x, y -> update every 20 ms)",
        refuted={"stress": ("atomicity", "H13"), "seed": ("atomicity", "H13")},
        seed=_row_target("posebus", fixes=("h2",), profile="seed")),
    "i2c": Row(
        "i2c", "I2C bus (Wire)", "g_i2cMutex", (I2C_PROBE, "g_i2cMutex"),
        _row_target("i2c", i2c_probe_rig),
        _row_target("i2c", i2c_probe_rig, ("h2",), CALIBRATE),
        "fix h2 (the ToF task locks per transaction: far more interleaving) while the "
        "calibration drives the motors", messages=("I2C bus",)),
    "lidar_grid": Row(
        "lidar_grid", "LidarService grid", "portENTER_CRITICAL (mux_)",
        ("LidarService.grid_", "LidarService.strip_", "LidarService.ok_",
         "LidarService.gen_"),
        _row_target("lidar_grid", grid_reader_rig),
        _row_target("lidar_grid", grid_reader_rig, scenario=CALIBRATE),
        "a calibration run (the robot moves, the grid changes every frame); both targets with "
        "a LidarProjector-like reader (core 0, every 33 ms), as the shipped build has no "
        "reader of the grid", seed=_row_target("lidar_grid", profile="seed")),
    "calib_tags": Row(
        "calib_tags", "CalibService tag observations", "portMUX_TYPE (tagMux_)",
        ("CalibService.pendingTag_", "CalibService.tagMux_"),
        _row_target("calib_tags", check=check_calib_tags_default),
        _row_target("calib_tags", scenario=CALIBRATE),
        "a calibration run (its tick consumes the tag sightings of the cam task)"),
    "pose_tags": Row(
        "pose_tags", "PoseService tag observations", "portMUX_TYPE (tagMux_)",
        ("PoseService.pending_", "PoseService.tagMap_", "PoseService.tagMux_"),
        None, None,
        not_checked="the shipped build has no PoseService (firmware-tasks.md, svc-lidar-pose.md "
        "section 6): checked on the seed profile only",
        seed=_row_target("pose_tags", profile="seed")),
    "ws_send": Row(
        "ws_send", "WebSocket send", "SemaphoreHandle_t sendMtx_ (WebWS)", (WS_PROBE,),
        _row_target("ws_send", ws_probe_rig),
        _row_target("ws_send", ws_probe_rig, scenario=CALIBRATE),
        "a calibration run (loopTask and async_tcp send calib_status texts while the WiFi TX "
        "task sends telemetry)", refuted={"stress": ("race", "H8")}),
}
