"""H22: priority/preemption effects (firmware-locking.md H22 a and b; c is test_flash_stall.py).

(a) async_tcp (priority 10, core 1) runs the portal's handlers. A GET /config whose page build
computes 100 ms (the spec's test: the modelled cost of the ~16 KB page is 0.7 ms, so the test
raises COSTS["portal.page"] to 100 ms) lands while lidar holds g_i2cMutex and odom waits for it:
odom's 60 ms lock wait times out (a lost yaw read), odom publishes nothing for ~107 ms and
motion writes nothing for ~103 ms (both 8.4 / 23.7 ms without the request; with the real 0.7 ms
page nothing changes). Fix h22 builds the page in a one-shot priority-1 task while async_tcp
waits blocked: the control tasks preempt the build, their gaps stay as without the request, and
the reply comes ~111 ms later instead of ~100 ms. fix h2 is on in (a) so that lidar holds the
bus per transaction (without it the ToF bring-up and H2's ~90 ms holds hide everything else).

(b) cam (priority 1, core 0) holds WebWS's sendMtx_ for its 40 us AprilTag send. The modelled
Wi-Fi/lwIP traffic never preempts it for long (25-60 us per frame), so the test injects a 30 ms
CPU burst by a priority-19 task on core 0 (above cam and tcpip), started inside that send; the
camera is switched on at 4.1 s so that the tag sends fall just before the 5 Hz pose. net_tx's
20 ms take times out and the pose is dropped: the host sees seq 15 then 17. With h22 net_tx keeps
the pose due and its next 5 ms pass sends it: seq 16 arrives ~29 ms late, no seq is missing.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import pytest

from emu.freertos import (
    cpu_us,
    pcTaskGetName,
    vTaskDelete,
    xTaskCreatePinnedToCore,
    xTaskGetCurrentTaskHandle,
)
from emu.hooks import Monitor
from robot.assembly import build_robot
from robot.http_routes import HttpReply, Port80
from robot.live_net import HttpRequest, LiveNet
from services.config import config_portal_service as portal_mod
from services.costs import Cost
from services.fixes import FirmwareFixes
from services.net.ws_packets import PosePacket
from world.scenario import TextCommand, TimelineEntry, VectorCommand, default_scenario

ARM_MS, END_MS = 3200.0, 3800.0  # the request lands in the first wait on lidar after 3.3 s
LAND_AFTER_MS = 3300.0
HEAVY_PAGE_US = 100_000.0


class LandWhileLidarHoldsTheBus(Monitor):
    """Posts GET /config the moment odom blocks on g_i2cMutex held by lidar (after 3.3 s)."""

    def __init__(self) -> None:
        self.net: LiveNet | None = None
        self.at_ms: float | None = None

    def blocked(self, t_ns: int, task: Any, reason: str, obj: Any, core: int, nxt: Any) -> None:
        if self.net is None or self.at_ms is not None or t_ns < LAND_AFTER_MS * 1e6:
            return
        holder = getattr(obj, "holder", None)
        if getattr(obj, "name", None) == "g_i2cMutex" and task.name == "odom" \
                and holder is not None and holder.name == "lidar":
            self.at_ms = t_ns / 1e6
            self.net.post_at(t_ns, "http", 1, HttpRequest(1, "GET", "/config", b"", ""))


def _gap_ms(times_ns: list[int]) -> float:
    t = [x for x in times_ns if ARM_MS * 1e6 < x < END_MS * 1e6]
    return max((b - a) / 1e6 for a, b in zip(t, t[1:], strict=False))


def _portal_run(fixes: FirmwareFixes, request: bool) -> dict[str, Any]:
    """Odom/motion figures in ARM_MS..END_MS with the robot turning, and the GET's reply time."""
    trig = LandWhileLidarHoldsTheBus()
    sc = dataclasses.replace(default_scenario(), duration_ms=END_MS,
                             timeline=(TimelineEntry(2500.0, VectorCommand(0.0, 0.0, 0.3)),))
    r = build_robot(sc, fixes=fixes, monitors=[trig])
    k = r.kernel
    replies: dict[int, tuple[float, HttpReply]] = {}
    port = Port80(lambda: r.app.firmware,
                  lambda i, rep: replies.__setitem__(i, (k.now_ns / 1e6, rep)))
    net = LiveNet(k, port.handle)
    k.hw["net"] = r.net = net
    try:
        r.run(until_ms=ARM_MS)
        fw = r.app.firmware
        odom0, motion0 = fw.odom.stats.read_failures, fw.motion.stats.lock_timeouts
        if request:
            trig.net = net
        r.run(until_ms=END_MS)
        out = {"odom_lock_timeouts": fw.odom.stats.read_failures - odom0,
               "motion_lock_timeouts": fw.motion.stats.lock_timeouts - motion0,
               "odom_gap_ms": _gap_ms(fw.odom.stats.publish_ns),
               "motion_gap_ms": _gap_ms(fw.motion.stats.write_ns),
               "landed_ms": trig.at_ms}
        if 1 in replies:
            t, rep = replies[1]
            assert rep.status == 200
            out["reply_after_ms"] = t - trig.at_ms
        return out
    finally:
        r.close()


@pytest.fixture
def heavy_page(monkeypatch: pytest.MonkeyPatch) -> None:
    """The spec's injected load: the /config page handler computes 100 ms in async_tcp."""
    monkeypatch.setitem(portal_mod.COSTS, "portal.page",
                        Cost(HEAVY_PAGE_US, 0, "test: a 100 ms CPU-bound handler (H22a)"))


def test_the_real_portal_page_barely_delays_the_control_tasks() -> None:
    quiet = _portal_run(FirmwareFixes(h2=True), request=False)
    page = _portal_run(FirmwareFixes(h2=True), request=True)
    assert page["landed_ms"] is not None and page["reply_after_ms"] < 2  # 0.7 ms of page
    assert page["odom_lock_timeouts"] == page["motion_lock_timeouts"] == 0
    assert page["odom_gap_ms"] == pytest.approx(quiet["odom_gap_ms"], abs=1)  # 8.4 ms
    assert page["motion_gap_ms"] == pytest.approx(quiet["motion_gap_ms"], abs=1)  # 23.7 ms


@pytest.mark.usefixtures("heavy_page")
@pytest.mark.parametrize("h22", [False, True])
def test_a_computing_portal_handler_preempts_lidar_holding_the_bus(h22: bool) -> None:
    res = _portal_run(FirmwareFixes(h2=True, h22=h22), request=True)
    assert res["landed_ms"] is not None
    assert res["reply_after_ms"] >= HEAVY_PAGE_US / 1000
    if h22:  # the build runs below the control tasks: their gaps are the quiet ones
        assert res["odom_lock_timeouts"] == res["motion_lock_timeouts"] == 0
        assert res["odom_gap_ms"] < 10 and res["motion_gap_ms"] < 25
    else:  # odom timed out behind lidar, which async_tcp kept off the core
        assert res["odom_lock_timeouts"] >= 1
        assert res["odom_gap_ms"] > HEAVY_PAGE_US / 1000
        assert res["motion_gap_ms"] > HEAVY_PAGE_US / 1000


# ---- (b) ---------------------------------------------------------------------------------
CAM_ON_MS = 4100.0  # the tag sends (200 ms apart) then come ~0.7 ms before the 5 Hz pose
BURST_MS, BURST_PRIO, BURST_CORE = 30.0, 19, 0
B_ARM_MS, B_END_MS = 4500.0, 5200.0


def _pose_run(fixes: FirmwareFixes, burst: bool) -> dict[str, Any]:
    """Pose frames the host got in B_ARM_MS..B_END_MS; with ``burst``, core 0 is taken for
    BURST_MS from inside cam's first tag send after B_ARM_MS (cam holds sendMtx_)."""
    base = default_scenario()
    timeline = (dataclasses.replace(base.timeline[0], t_ms=CAM_ON_MS),) + base.timeline[1:]
    r = build_robot(dataclasses.replace(base, duration_ms=B_END_MS, timeline=timeline),
                    fixes=fixes)
    try:
        r.run(until_ms=B_ARM_MS)
        fw = r.app.firmware
        ws = fw.ws
        send_all = ws._all
        seen: dict[str, Any] = {"armed": burst, "at_ms": None, "holder": None}

        def core0_burst(_arg: Any) -> None:
            seen["holder"] = pcTaskGetName(ws.send_mtx_.holder)
            cpu_us(BURST_MS * 1000)
            vTaskDelete(None)

        def all_(frame: bytes | str) -> None:  # binaryAll, inside sendMtx_
            if seen["armed"] and pcTaskGetName(xTaskGetCurrentTaskHandle()) == "cam":
                seen["armed"] = False
                seen["at_ms"] = r.kernel.now_ns / 1e6
                xTaskCreatePinnedToCore(core0_burst, "core0_burst", 2048, None, BURST_PRIO,
                                        None, BURST_CORE)
            send_all(frame)
        ws._all = all_
        dropped0 = ws.stats.dropped_binary
        r.run(until_ms=B_END_MS)
        poses = [(s.t_ns / 1e6, PosePacket.unpack(s.frame).seq) for s in r.net.outbox
                 if isinstance(s.frame, bytes) and len(s.frame) == 20
                 and B_ARM_MS * 1e6 < s.t_ns]
        return {"seqs": [q for _, q in poses], "times": [t for t, _ in poses],
                "timeouts": ws.stats.dropped_binary - dropped0, "burst_ms": seen["at_ms"],
                "holder": seen["holder"]}
    finally:
        r.close()


@pytest.mark.parametrize("h22", [False, True])
def test_cam_preempted_holding_sendMtx_costs_a_pose(h22: bool) -> None:
    quiet = _pose_run(FirmwareFixes(h2=True, h22=h22), burst=False)
    hit = _pose_run(FirmwareFixes(h2=True, h22=h22), burst=True)
    q = quiet["seqs"]
    assert q == list(range(q[0], q[0] + len(q))) and quiet["timeouts"] == 0
    assert hit["holder"] == "cam"  # the burst ran while cam held sendMtx_
    assert hit["timeouts"] == 1  # net_tx's 20 ms take timed out once
    pose_due = [t for t in quiet["times"] if t > hit["burst_ms"]][0]
    assert pose_due - hit["burst_ms"] < BURST_MS - 20  # the pose fell due inside the burst
    if h22:  # the pose went out late, with its seq
        assert hit["seqs"] == q
        late = [t for t in hit["times"] if t > hit["burst_ms"]][0] - pose_due
        assert BURST_MS - 5 < late < BURST_MS + 5
    else:  # silently dropped: the host sees a gap in the seqs
        assert len(hit["seqs"]) == len(q) - 1
        missing = sorted(set(q) - set(hit["seqs"]))
        assert len(missing) == 1 and missing[0] + 1 in hit["seqs"]  # seq 16: 15, then 17


# ---- (a) the camera waits --------------------------------------------------------------
CAM_CMD_MS, VEC_AFTER_MS = 4000.0, 10.0


def _vector_latency_ms(fixes: FirmwareFixes) -> tuple[float, bool]:
    """How long a vector sent VEC_AFTER_MS after {"camera":"on"} took to reach motion, and
    whether the camera ended up initialised."""
    timeline = (TimelineEntry(CAM_CMD_MS, TextCommand('{"camera":"on"}')),
                TimelineEntry(CAM_CMD_MS + VEC_AFTER_MS, VectorCommand(0.3, 0.0, 0.0)))
    r = build_robot(dataclasses.replace(default_scenario(), timeline=timeline,
                                        duration_ms=CAM_CMD_MS + 400), fixes=fixes)
    try:
        r.run(until_ms=CAM_CMD_MS - 100)
        fw = r.app.firmware
        seen: list[float] = []
        set_vec = fw.motion.set_command_vec

        def spy(*a: float) -> None:
            seen.append(r.kernel.now_ns / 1e6)
            set_vec(*a)
        fw.motion.set_command_vec = spy
        r.run(until_ms=CAM_CMD_MS + 400)
        assert len(seen) == 1
        return seen[0] - (CAM_CMD_MS + VEC_AFTER_MS), r.kernel.hw["camera"].initialised
    finally:
        r.close()


@pytest.mark.parametrize("h22", [False, True])
def test_camera_on_in_async_tcp_holds_back_a_motion_command(h22: bool) -> None:
    late, on = _vector_latency_ms(FirmwareFixes(h2=True, h22=h22))
    assert on  # the camera came on either way
    if h22:
        assert late < 1
    else:  # async_tcp sat in the 50 ms clock pre-warm and the ~120 ms esp_camera_init
        assert late > 150


def test_with_h22_the_portal_answers_saves_and_reboots_as_before(tmp_path: Any) -> None:
    from services.config.config_portal_service import POST_OK_JSON
    from tests.services.test_config_portal_service import FORM, Portal
    p = Portal(fs_root=tmp_path, duration_ms=5200.0, fixes=FirmwareFixes(h14=True, h22=True))
    try:
        p.request(1, 2900.0, "GET", "/api/config")
        p.request(2, 3000.0, "GET", "/config")
        p.request(3, 3500.0, "POST", "/api/config", FORM)
        p.robot.run(until_ms=5200.0)
        jobs = [task for _, task in p.tasks.created if task.name == "portal_job"]
        assert len(jobs) == 3 and all(t.base_prio == 1 and t.affinity == 1 for t in jobs)
        assert [p.replies[i][1].status for i in (1, 2, 3)] == [200, 200, 200]
        assert p.replies[3][1].body == POST_OK_JSON.encode()
        assert [s for _, s in p.lines()].count("[BugBot] setup()") == 2  # rebooted
        assert "width_mm=100.0" in (tmp_path / "config" / "arena.cfg").read_text()
    finally:
        p.robot.close()
