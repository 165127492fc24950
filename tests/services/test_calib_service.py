"""CalibService (svc-motion-odom.md section 5): the phase table, the fit, status, kinematics.cfg."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import pytest

from emu.freertos import vTaskDelay
from services.calib_service import CALIB_ERROR, DONE, ERRORS, IDLE, WAIT_TAG, CalibService
from services.config.kinematics_cfg import KINEMATICS_PATH, parse_kinematics
from services.config.littlefs import LittleFS
from services.core.odometry_lib import Pose2D
from tests.services.kernel_call import in_kernel

V_FWD, V_LAT, W_ROT = 200.0, 150.0, 1.5  # the simulated robot: mm/s, mm/s, rad/s per unit


@dataclass
class Hit:
    id: int
    az_deg: float
    dist_mm: float


class Sim:
    """A point robot 300 mm in front of a tag, driven by the calibration's commands."""

    def __init__(self) -> None:
        self.x = self.y = self.yaw = 0.0
        self.cmd = (0.0, 0.0, 0.0)
        self.cmds: list[tuple[float, float, float]] = []

    def set_command_vec(self, a: float, b: float, c: float) -> None:
        self.cmd = (a, b, c)
        self.cmds.append(self.cmd)

    def get(self) -> Pose2D:
        return Pose2D(self.x, self.y, self.yaw)

    def step(self, dt: float) -> None:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        f = c * self.cmd[0] + s * self.cmd[1]  # undo the field-centric pre-rotation
        lat = -s * self.cmd[0] + c * self.cmd[1]
        self.x += V_FWD * f * dt
        self.y += V_LAT * lat * dt  # + right
        self.yaw += W_ROT * self.cmd[2] * dt

    def tag(self) -> Hit:
        d = 300.0 - self.x
        return Hit(2, math.degrees(math.atan2(-self.y, d)), math.hypot(d, self.y))


class WS:
    def __init__(self) -> None:
        self.texts: list[str] = []

    def send_text(self, t: str) -> bool:
        self.texts.append(t)
        return True


def run_calibration(fs: LittleFS | None, tags: bool = True, ms: int = 20000) -> tuple:
    sim, ws = Sim(), WS()
    cal = CalibService()

    def body() -> int:
        cal.begin(sim, sim, ws, fs)
        cal.trigger()
        for i in range(ms // 2):
            vTaskDelay(2)
            sim.step(0.002)
            if tags and i % 33 == 0:
                cal.on_april_tags(1, [sim.tag()])
            cal.tick()
            if cal.phase_ in (DONE, CALIB_ERROR):
                break
        return cal.phase_
    phase = in_kernel(body, until_ms=ms + 1000)
    return phase, cal, ws, sim


def test_full_run_fits_the_simulated_robot_and_writes_kinematics(tmp_path: Path):
    (tmp_path / "config").mkdir()  # ConfigService has written its files there at boot
    fs = LittleFS(str(tmp_path))
    fs.begin()
    phase, cal, ws, sim = run_calibration(fs)
    assert phase == DONE
    m = cal.model
    assert m.k_lin_fwd_mm_s == pytest.approx(V_FWD, rel=0.05)
    assert m.k_rot_rad_s == pytest.approx(W_ROT, rel=0.05)
    assert m.k_lin_lat_mm_s == pytest.approx(V_LAT, rel=0.1)
    assert ws.texts[0] == '{"calib_status":"running","phase":"waiting_tag","progress":0}'
    progress = [int(t.split('"progress":')[1].rstrip("}")) for t in ws.texts if "running" in t]
    assert progress == [0, 5, 10, 20, 30, 40, 45, 55, 65, 70, 80]
    assert ws.texts[-1].startswith('{"calib_status":"done","k_lin_fwd":')
    saved = parse_kinematics((tmp_path / KINEMATICS_PATH.lstrip("/")).read_bytes())
    assert saved.calibrated and saved.k_lin_fwd_mm_s == pytest.approx(m.k_lin_fwd_mm_s, abs=1e-3)
    assert sim.cmds[-1] == (0.0, 0.0, 0.0)


def test_no_tag_errors_after_4_s():
    phase, cal, ws, sim = run_calibration(None, tags=False, ms=6000)
    assert phase == CALIB_ERROR
    assert ws.texts[-1] == '{"calib_status":"error","msg":"' + ERRORS["no_tag"] + '"}'
    assert sim.cmds[-1] == (0.0, 0.0, 0.0) and not cal.is_running()


def test_trigger_twice_and_cancel():
    sim, ws = Sim(), WS()
    cal = CalibService()

    def body() -> list[int]:
        cal.begin(sim, sim, ws, None)
        cal.cancel()  # not running: nothing
        cal.trigger()
        cal.trigger()  # ignored while running
        p = [cal.phase_]
        cal.cancel()
        p.append(cal.phase_)
        return p
    assert in_kernel(body) == [WAIT_TAG, IDLE]
    assert ws.texts == ['{"calib_status":"running","phase":"waiting_tag","progress":0}',
                        '{"calib_status":"idle"}']
    assert sim.cmds == [(0.0, 0.0, 0.0)]
