"""Ground truth for tests and reports: pose, velocity and the tags the camera can see."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from world.arena import Arena
from world.camera import NEAR_MM, CameraModel, CameraPose
from world.raycast import RayScene, cast

OCCLUSION_TOLERANCE_MM = 1.0


@dataclass(frozen=True)
class Pose:
    """Robot pose in the arena frame: mm, mm, rad (CCW, wrapped to (-pi, pi])."""

    x_mm: float
    y_mm: float
    yaw_rad: float

    @property
    def yaw_deg(self) -> float:
        """Yaw in degrees."""
        return math.degrees(self.yaw_rad)


@dataclass(frozen=True)
class Velocity:
    """Robot velocity: world frame (mm/s), body frame (forward, left mm/s) and yaw rate."""

    vx_mm_s: float
    vy_mm_s: float
    forward_mm_s: float
    left_mm_s: float
    yaw_rate_rad_s: float


@dataclass(frozen=True)
class TagView:
    """A tag fully inside the 160x120 frame, facing the camera and not occluded."""

    id: int
    distance_mm: float  # camera to tag centre
    depth_mm: float  # along the optical axis
    bearing_deg: float  # positive: right of the image centre (the firmware's az)
    elevation_deg: float  # positive: above the centre
    u_px: float  # projected centre, 160x120 pixel coordinates
    v_px: float
    yaw_deg: float  # view angle off the tag normal; positive when its right edge is nearer
    edge_px: float  # mean projected length of the black square's vertical edges
    margin_px: float  # distance of the black square to the frame border (its white border
    #                   must be in view too for a detector to find it: about edge_px / 6)


def wrap_angle(a: float) -> float:
    """Angle wrapped to (-pi, pi]."""
    a = math.fmod(a + math.pi, 2 * math.pi)
    if a <= 0:
        a += 2 * math.pi
    return a - math.pi


def visible_tags(camera: CameraModel, arena: Arena, scene: RayScene, pose: CameraPose,
                 width: int = 160, height: int = 120) -> list[TagView]:
    """Tags whose black square lies fully in the frame, facing the camera, unoccluded."""
    views: list[TagView] = []
    for tag in arena.tags:
        nx, ny = tag.normal
        to_cam = pose.origin - np.array([tag.x, tag.y, tag.z])
        if nx * to_cam[0] + ny * to_cam[1] <= 0:
            continue
        corners = tag.corners(tag.black_size)
        uv, depth = camera.project(corners, pose, width, height)
        if np.any(depth < NEAR_MM) or np.any(uv < 0) or np.any(uv[:, 0] > width) \
                or np.any(uv[:, 1] > height):
            continue
        centre = np.array([tag.x, tag.y, tag.z])
        dist = float(np.linalg.norm(centre - pose.origin))
        hit, _ = cast(scene, pose.origin, ((centre - pose.origin) / dist)[None, :], floor=False)
        if hit[0] < dist - OCCLUSION_TOLERANCE_MM:
            continue
        (u, v), = camera.project(centre[None, :], pose, width, height)[0]
        pc = pose.to_camera(centre[None, :])[0]
        left = float(np.linalg.norm(uv[0] - uv[3]))
        right = float(np.linalg.norm(uv[1] - uv[2]))
        horiz = math.hypot(to_cam[0], to_cam[1])
        cos_view = min(1.0, (nx * to_cam[0] + ny * to_cam[1]) / horiz)
        sign = 1.0 if depth[1] + depth[2] <= depth[0] + depth[3] else -1.0
        views.append(TagView(
            id=tag.id, distance_mm=dist, depth_mm=float(pc[2]),
            bearing_deg=math.degrees(math.atan2(pc[0], pc[2])),
            elevation_deg=math.degrees(math.atan2(-pc[1], math.hypot(pc[0], pc[2]))),
            u_px=float(u), v_px=float(v), yaw_deg=sign * math.degrees(math.acos(cos_view)),
            edge_px=(left + right) / 2,
            margin_px=float(min(uv[:, 0].min(), uv[:, 1].min(), width - uv[:, 0].max(),
                                height - uv[:, 1].max())),
        ))
    return views
