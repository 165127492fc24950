"""The seed profile end to end: all five flows on the default scenario, the summary figures,
and the hazards of the new services in the robot (H6, H13)."""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest

from robot.assembly import build_robot
from robot.cli import main
from robot.run_figures import SAMPLE_MS, PoseTrack, summary_dict
from robot.run_summary import RunSummary
from services.core.pose_bus import PoseBus
from services.fixes import FirmwareFixes
from services.net.ws_codec import decode_outgoing
from services.net.ws_packets import AprilTagsPacket, MapFullPacket, Scan3DPacket
from world.scenario import TextCommand, TimelineEntry, VectorCommand, default_scenario


def run(duration_ms: float, fixes: FirmwareFixes | None = None, **kw: Any) -> tuple:
    summary = RunSummary()
    sc = default_scenario()
    if "timeline" in kw:
        sc = replace(sc, timeline=kw.pop("timeline"))
    r = build_robot(sc, fixes=fixes, monitors=[summary], **kw)
    track = PoseTrack()
    for i in range(1, int(duration_ms // SAMPLE_MS) + 1):
        r.run(until_ms=i * SAMPLE_MS)
        track.sample(r)
    return r, summary, track


@pytest.fixture(scope="module")
def seed_run() -> Iterator[tuple]:
    r, summary, track = run(16000)
    yield r, summary, track
    r.close()


def packets(r: Any, kind: type) -> list[Any]:
    out = []
    for s in r.net.outbox:
        if isinstance(s.frame, bytes):
            p = decode_outgoing(s.frame)
            if isinstance(p, kind):
                out.append(p)
    return out


def test_seed_is_the_default_and_every_flow_sends(seed_run):
    r, summary, track = seed_run
    assert r.profile == "seed" and not r.kernel.findings
    d = summary_dict(r, summary, track, 16000, 1.0)
    sent = d["packets_sent"]
    assert 72 <= sent["pose"] <= 74 and sent["scan3d"] > 40 and sent["map"] >= 1  # 5 Hz
    assert sent["map_delta"] > 40 and sent["apriltags"] > 30 and sent["snapshot"] == 0
    tags = packets(r, AprilTagsPacket)
    gaps = [b.t_ms - a.t_ms for a, b in zip(tags, tags[1:], strict=False)]
    assert min(gaps) >= 200  # at most 5 Hz
    assert tags[0].t_ms > 4000  # the camera is suspended until {"camera":"on"} at 4 s
    scans = packets(r, Scan3DPacket)
    assert all(1 <= len(s.points) <= 8 for s in scans)  # row 3 only
    full = packets(r, MapFullPacket)[0]
    assert full.header.cell_mm == 50 and (full.header.nx, full.header.ny) == (64, 64)


def test_seed_tasks_cores_priorities_and_rates(seed_run):
    r, summary, _ = seed_run
    rows = {x["task"]: x for x in summary.task_rows(r.kernel.now_ns)}
    assert (rows["pose"]["core"], rows["pose"]["prio"]) == (1, 2)
    assert (rows["cam"]["core"], rows["cam"]["prio"]) == (0, 1)
    assert rows["pose"]["period_p50_ms"] == pytest.approx(20, abs=0.5)
    fw = r.app.firmware
    assert fw.pose_svc.stats.cycles > 700
    assert 13.0 < fw.apriltag.stats.frames / 11.5 < 15.5  # ~15 fps from camera-on to the end


def test_seed_localises_from_tags_and_publishes_xy(seed_run):
    r, summary, track = seed_run
    d = summary_dict(r, summary, track, 16000, 1.0)
    est, true = d["pose"]["estimated"], d["pose"]["true"]
    assert est[0] != 0.0 and est[1] != 0.0  # the EKF writes x/y into PoseBus
    assert math.hypot(est[0] - true[0], est[1] - true[1]) < 200
    assert d["pose"]["rms_error_mm_since_camera"] < 200
    assert set(d["tags_detected"]["per_id"]) >= {"2", "3"}
    assert 0.0 < d["map_iou"] <= 1.0


def test_shipped_keeps_xy_at_zero_and_sends_no_scan_or_map():
    r, summary, track = run(6000, profile="shipped")
    try:
        d = summary_dict(r, summary, track, 6000, 1.0)
        assert d["profile"] == "shipped" and d["map_iou"] is None
        assert d["pose"]["estimated"][:2] == [0.0, 0.0]
        assert d["packets_sent"]["scan3d"] == d["packets_sent"]["map_delta"] == 0
        assert d["packets_sent"]["apriltags"] > 0  # main.cpp does run the camera and tags
        assert "pose" not in {t.name for t in r.kernel.tasks}
    finally:
        r.close()


class PoseWrites:
    """Wrap PoseBus.update/update_yaw: who writes, and odom updates that overwrite another x."""

    def __init__(self, mp: pytest.MonkeyPatch) -> None:
        self.lost = 0
        self.writes: dict[str, int] = {}
        orig, orig_yaw = PoseBus.update, PoseBus.update_yaw

        def who() -> str:
            from emu.kernel import current_kernel
            return current_kernel().current_task.name

        def update(bus: PoseBus, p: Any) -> None:
            name = who()
            if name == "odom" and bus.peek().x_mm != p.x_mm:
                self.lost += 1
            self.writes[name] = self.writes.get(name, 0) + 1
            orig(bus, p)

        def update_yaw(bus: PoseBus, yaw: float) -> None:
            self.writes["odom.update_yaw"] = self.writes.get("odom.update_yaw", 0) + 1
            orig_yaw(bus, yaw)
        mp.setattr(PoseBus, "update", update)
        mp.setattr(PoseBus, "update_yaw", update_yaw)


@pytest.mark.parametrize("h13", [False, True])
def test_h13_two_real_pose_bus_writers(monkeypatch, h13):
    """The seed build has the second PoseBus writer H13 needs. On the nominal schedule odom
    (priority 3) is never preempted by pose (priority 2, same core) between its get and
    update, so no x/y is lost here; the lost update needs a schedule that delays odom in that
    gap (the atomicity detector predicts it, tests/races). Fix h13: odom never does the
    two-section read-modify-write at all."""
    w = PoseWrites(monkeypatch)
    r, _, _ = run(6500, FirmwareFixes(h2=True, h13=h13))
    r.close()
    assert w.writes.get("pose", 0) > 100  # PoseService publishes x, y, yaw at 50 Hz
    assert w.lost == 0
    if h13:
        assert w.writes.get("odom", 0) == 0 and w.writes["odom.update_yaw"] > 100
    else:
        assert w.writes["odom"] > 100 and "odom.update_yaw" not in w.writes


@pytest.mark.parametrize("h13", [False, True])
def test_h13_atomicity_detector_on_the_seed_pose_bus(h13):
    """With the real second writer, PoseService's get -> update over two sections of
    PoseBus.mux_ can be preempted by odom (priority 3 on its core): odom's yaw store lands in
    the gap and is overwritten. Fix h13 publishes PoseService's pose in one section."""
    from emu.detectors.atomicity import Atomicity
    sc = replace(default_scenario(), duration_ms=6500)
    r = build_robot(sc, fixes=FirmwareFixes(h2=True, h13=h13), monitors=[Atomicity()],
                    stop_on="never")
    try:
        r.run(until_ms=6500)
        pose_rmw = [f for f in r.kernel.findings if f.kind == "atomicity"
                    and "'pose' reads it at services/pose_service.py" in f.message
                    and "'odom'" in f.message]
        assert bool(pose_rmw) != h13
    finally:
        r.close()


@pytest.mark.parametrize("h6", [False, True])
def test_h6_host_vector_during_calibration(h6):
    timeline = (TimelineEntry(4000, TextCommand('{"camera":"on"}')),
                TimelineEntry(4500, TextCommand('{"cmd":"calibrate"}')),
                TimelineEntry(4600, VectorCommand(0.0, 0.0, 0.5)))
    r, _, _ = run(4700, FirmwareFixes(h6=h6), timeline=timeline)
    try:
        fw = r.app.firmware
        assert fw.calib.is_running()
        cmd = fw.motion.cmd_.peek()["rotational"]
        texts = [s.frame for s in r.net.outbox if isinstance(s.frame, str)]
        assert '{"calib_status":"running","phase":"waiting_tag","progress":0}' in texts
        assert (cmd == 0.0) if h6 else (cmd == pytest.approx(0.5))
    finally:
        r.close()


def test_cli_summary_json_and_plot(tmp_path: Path, capsys):
    js, png = tmp_path / "s.json", tmp_path / "p.png"
    code = main(["run", "--quiet", "--duration-ms", "5000", "--summary-json", str(js),
                 "--plot", str(png)])
    out, _ = capsys.readouterr()
    assert code == 0 and "Pose error over time" in out and "Packets sent:" in out
    d = json.loads(js.read_text())
    for key in ("tasks", "packets_sent", "pose", "tags_detected", "map_iou", "findings",
                "profile", "fixes"):
        assert key in d
    assert d["tasks"]["odom"]["rate_hz"] > 0 and d["profile"] == "seed" and d["fixes"] == []
    assert set(d["packets_sent"]) >= {"pose", "apriltags", "scan3d", "map", "map_delta",
                                      "snapshot"}
    assert len(d["pose"]["true"]) == 3 and len(d["pose"]["estimated"]) == 3
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_calibration_end_to_end_writes_kinematics_cfg():
    """{"cmd":"calibrate"} in front of tags 2 and 3: every phase, the fit and the file."""
    timeline = (TimelineEntry(4000, TextCommand('{"camera":"on"}')),
                TimelineEntry(4500, TextCommand('{"cmd":"calibrate"}')))
    r, _, _ = run(20000, FirmwareFixes(), timeline=timeline)
    try:
        texts = [s.frame for s in r.net.outbox if isinstance(s.frame, str) and "calib" in s.frame]
        progress = [int(t.split('"progress":')[1].rstrip("}")) for t in texts if "running" in t]
        assert progress == [0, 5, 10, 20, 30, 40, 45, 55, 65, 70, 80]
        assert texts[-1].startswith('{"calib_status":"done","k_lin_fwd":')
        cfg = (r.fs_root / "config" / "kinematics.cfg").read_text()
        values = dict(line.split("=") for line in cfg.split())
        assert values["calibrated"] == "1"
        assert 300 < float(values["k_lin_fwd"]) < 800  # the drive does 500 mm/s at full command
        assert 1.5 < float(values["k_rot"]) < 4.0  # 3 rad/s at full command
        assert any(line.startswith("[Calib] DONE  k_fwd=") for line in r.kernel.log)
    finally:
        r.close()


def test_race_detectors_see_the_new_shared_state():
    """The camera's volatile flag handshake (H7) is a data race the detector reports (and stops
    the run on). With the known races accepted (H15 callbacks, H7 camera flags, the chime stop
    flag, H1 detector pointer, H12 BMI270 offset written by PoseService's correctYawRad, H5
    command vector, H17 actuator state written by loopTask, async_tcp and the chime), the tag
    samples behind the two tagMux_ spinlocks race with nothing."""
    from emu.detectors import default_detectors
    from emu.detectors.base import Accept
    sc = replace(default_scenario(), duration_ms=5500)
    web = Accept("race", site="services/net/web_ws.py:*")
    r = build_robot(sc, fixes=FirmwareFixes(h2=True), monitors=[default_detectors(accept=[web])])
    try:
        r.run(until_ms=5500)
        races = [f.message for f in r.kernel.findings if f.kind == "race"]
        assert any("'CameraService.sleepRequested_'" in m for m in races)
    finally:
        r.close()
    known = [web] + [Accept("race", site=f"services/{f}:*") for f in (
        "camera_service.py", "main.py", "apriltag_service.py", "drivers/bmi270_driver.py",
        "motion_service.py", "droid_chime.py", "actuator_service.py")]
    r = build_robot(sc, fixes=FirmwareFixes(h2=True),
                    monitors=[default_detectors(accept=known)])
    try:
        r.run(until_ms=5500)
        assert r.kernel.now_ns == 5500 * 1_000_000
        assert not [f for f in r.kernel.findings if f.kind == "race"]
        assert r.app.firmware.pose_svc.stats.pos_updates > 0  # tags did cross the spinlock
    finally:
        r.close()
