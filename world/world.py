"""The World the device models sense and drive (docs/CONTRACT.md: World interface seen by devices).

Physics runs in fixed steps (1 ms by default) in lockstep with virtual time: `advance_to(t_ns)`
performs every whole step that ends at or before t_ns; sensors sample the state of the last step.
All randomness comes from numpy generators seeded from the scenario seed, one stream per purpose,
so sampling a sensor never changes the trajectory.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from world.arena import Arena
from world.camera import CameraModel
from world.drive import DriveModel
from world.integrator import BodyIntegrator
from world.raycast import RayScene
from world.robot_body import make_robot
from world.scenario import Scenario, default_scenario
from world.space import StepClock, make_space
from world.tof_rays import ToFModel, ToFReading
from world.truth import Pose, TagView, Velocity, visible_tags, wrap_angle

GRAVITY_M_S2 = 9.80665


@dataclass(frozen=True)
class CameraState:
    """What a camera frame shows: the body pose and yaw rate at a step, and that step's time."""

    x: float
    y: float
    yaw: float
    w: float
    t_ns: int
_TOF_STREAM, _CAMERA_STREAM = 0x70F, 0xCA3


class World:
    """Arena, robot body and drive, and the sensor truth sampled by the chip models."""

    def __init__(self, scenario: Scenario | None = None) -> None:
        sc = scenario if scenario is not None else default_scenario()
        self.scenario = sc
        self.arena = Arena.from_scenario(sc)
        self.scene = RayScene.from_arena(self.arena)
        self.space = make_space()
        self.arena.add_to_space(self.space, sc.physics.wall_friction)
        self.body = make_robot(self.space, sc.robot.x_mm, sc.robot.y_mm,
                               math.radians(sc.robot.yaw_deg), sc.physics.wall_friction)
        self.clock = StepClock(sc.physics.step_ns)
        drive_seed = sc.drive.seed if sc.drive.seed is not None else sc.seed
        self.drive = DriveModel(sc.drive, drive_seed, sc.physics.step_ns)
        self.tof = ToFModel(sc.tof, self.scene, np.random.default_rng([sc.seed, _TOF_STREAM]))
        self.camera = CameraModel(sc.camera, self.arena,
                                  np.random.default_rng([sc.seed, _CAMERA_STREAM]))
        self._body = BodyIntegrator(self.space, self.body, self.arena, self.drive, self.clock)
        self._tof_cache: tuple[tuple[int, bool | None], ToFReading] | None = None
        self._frame_cache: tuple[tuple, np.ndarray] | None = None

    @classmethod
    def from_default(cls) -> World:
        """The world of the built-in default scenario."""
        return cls(default_scenario())

    # ------------------------------------------------------------ time and actuation

    @property
    def now_ns(self) -> int:
        """Virtual time of the last physics step."""
        return self.clock.t_ns

    def advance_to(self, t_ns: int) -> None:
        """Step the physics in fixed steps up to `t_ns` (a time in the past does nothing)."""
        self._body.run(self.clock.steps_until(t_ns))

    def set_motor_duties(self, duties: Sequence[float], t_ns: int | None = None) -> None:
        """Signed duties in [-1, 1] in the order BR, FR, BL, FL; they act from the current
        step on (pass `t_ns` to advance to that time first)."""
        if t_ns is not None:
            self.advance_to(t_ns)
        self.drive.set_duties(duties)

    @property
    def motor_duties(self) -> tuple[float, float, float, float]:
        """The duties currently applied (BR, FR, BL, FL)."""
        return self.drive.duties

    # ------------------------------------------------------------ sensor truth

    def imu_truth(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """Body-frame (x forward, y left, z up) angular rate in rad/s and specific force in m/s^2
        (what an accelerometer reads: +g on z at rest) at the last step."""
        b = self._body
        c, s = math.cos(b.angle), math.sin(b.angle)
        ax, ay = b.accel
        accel = ((c * ax + s * ay) / 1000.0, (-s * ax + c * ay) / 1000.0, GRAVITY_M_S2)
        return (0.0, 0.0, b.w), accel

    def tof_reading(self, noise: bool | None = None) -> ToFReading:
        """The full ToF frame at the last step (cached per time, so repeated calls agree)."""
        key = (self.clock.t_ns, noise)
        if self._tof_cache is None or self._tof_cache[0] != key:
            b = self._body
            self._tof_cache = (key, self.tof.read(b.x, b.y, b.angle, noise))
        return self._tof_cache[1]

    def tof_truth(self, noise: bool | None = None) -> tuple[np.ndarray, np.ndarray]:
        """64 distances in mm (0 where invalid) and validity, in the VL53L5CX's zone order."""
        r = self.tof_reading(noise)
        return r.dist_mm, r.valid

    def camera_state(self) -> CameraState:
        """The camera's view at the last step, to render later (a frame taken now, read later)."""
        b = self._body
        return CameraState(b.x, b.y, b.angle, b.w, self.clock.t_ns)

    def camera_frame(self, width: int = 160, height: int = 120, *, hmirror: bool = True,
                     vflip: bool = False, at: CameraState | None = None) -> np.ndarray:
        """A uint8 grayscale frame at the last step, or as seen in ``at`` (true view with the
        firmware's mirror on); a fresh copy of a cached render: a still robot without image
        noise is not redrawn."""
        s = self.camera_state() if at is None else at
        noisy = self.scenario.camera.brightness_noise > 0
        blur = self.scenario.camera.motion_blur
        key = (s.x, s.y, s.yaw, s.w if blur else 0.0, s.t_ns if noisy else -1,
               width, height, hmirror, vflip)
        if self._frame_cache is None or self._frame_cache[0] != key:
            frame = self.camera.render(s.x, s.y, s.yaw, width, height, yaw_rate=s.w,
                                       hmirror=hmirror, vflip=vflip)
            self._frame_cache = (key, frame)
        return self._frame_cache[1].copy()

    def camera_jpeg(self, width: int = 160, height: int = 120, quality: int = 12, *,
                    hmirror: bool = True, vflip: bool = False) -> bytes:
        """The camera frame as JPEG bytes."""
        self.camera_frame(width, height, hmirror=hmirror, vflip=vflip)
        return CameraModel.jpeg(self._frame_cache[1], quality)  # type: ignore[index]

    # ------------------------------------------------------------ ground truth

    def pose(self) -> Pose:
        """True robot pose."""
        b = self._body
        return Pose(b.x, b.y, wrap_angle(b.angle))

    def velocity(self) -> Velocity:
        """True robot velocity (world and body frame)."""
        b = self._body
        c, s = math.cos(b.angle), math.sin(b.angle)
        return Velocity(b.vx, b.vy, c * b.vx + s * b.vy, -s * b.vx + c * b.vy, b.w)

    @property
    def distance_travelled(self) -> float:
        """Path length of the robot centre so far, in mm."""
        return self._body.distance

    def tags_in_view(self, width: int = 160, height: int = 120) -> list[TagView]:
        """Tags fully in the camera frame, facing it and not occluded."""
        b = self._body
        pose = self.camera.pose(b.x, b.y, b.angle)
        return visible_tags(self.camera, self.arena, self.scene, pose, width, height)

    def set_pose(self, x_mm: float, y_mm: float, yaw_rad: float) -> None:
        """Teleport the robot (tests, scripted set-ups); motion and drive lag are reset."""
        self.drive.stop_motion()
        self._body.teleport(x_mm, y_mm, yaw_rad)
        self._tof_cache = self._frame_cache = None
