"""VL53L5CX truth: the 64 zone rays from the sensor mount, ranges with the datasheet's noise.

Zone order is the chip's: z = 8*row + col, row 0 the top (most upward), col 0 the robot's right
(dev-vl53l5cx.md §10, svc-lidar-pose.md §1). Physical geometry, not the firmware's model:
theta = (3.5 - row) * fov/8 up, alpha = (col - 3.5) * fov/8 left, fov 45 deg; the ray is
(cos theta cos alpha, cos theta sin alpha, sin theta) and the value is the range along it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from world.raycast import RayScene, cast_from
from world.scenario import ToFSpec

ZONES = 64
NEAR_LIMIT_MM = 200.0  # below: constant sigma; above: sigma proportional to range (§12)
DROPOUT_START = 0.8  # fraction of the max range where dropouts begin
EDGE_RATIO = 0.15  # range step to a neighbour on another surface: a depth edge (status 9)


def zone_angles(fov_deg: float = 45.0, flip_lr: bool = False,
                flip_ud: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Elevation and azimuth (rad) of the 64 zones in report order; flips model mis-mounts."""
    step = math.radians(fov_deg) / 8
    rows, cols = np.divmod(np.arange(ZONES), 8)
    if flip_ud:
        rows = 7 - rows
    if flip_lr:
        cols = 7 - cols
    return (3.5 - rows) * step, (cols - 3.5) * step


def zone_directions(spec: ToFSpec) -> np.ndarray:
    """(64, 3) unit rays in the body frame (x forward, y left, z up) for the mount in `spec`."""
    theta, alpha = zone_angles(spec.fov_deg, spec.flip_lr, spec.flip_ud)
    d = np.stack([np.cos(theta) * np.cos(alpha), np.cos(theta) * np.sin(alpha),
                  np.sin(theta)], axis=1)
    p, y = math.radians(spec.pitch_deg), math.radians(spec.yaw_deg)
    pitch = np.array([[math.cos(p), 0, -math.sin(p)], [0, 1, 0], [math.sin(p), 0, math.cos(p)]])
    yaw = np.array([[math.cos(y), -math.sin(y), 0], [math.sin(y), math.cos(y), 0], [0, 0, 1]])
    return d @ pitch.T @ yaw.T


def range_limits(spec: ToFSpec) -> np.ndarray:
    """(64,) maximum range per zone: inner value at the centre, falling to the corner value."""
    rows, cols = np.divmod(np.arange(ZONES), 8)
    r = np.hypot(rows - 3.5, cols - 3.5)
    frac = (r - r.min()) / (r.max() - r.min())
    return spec.max_range_mm + (spec.corner_max_range_mm - spec.max_range_mm) * frac


@dataclass(frozen=True)
class ToFReading:
    """One frame of truth: reported ranges (0 where invalid) and what a chip model may need."""

    dist_mm: np.ndarray  # (64,) float, range with noise, 0.0 where not valid
    valid: np.ndarray  # (64,) bool
    true_mm: np.ndarray  # (64,) float, exact geometric range (inf: nothing)
    sigma_mm: np.ndarray  # (64,) modelled standard deviation
    kind: np.ndarray  # (64,) int8 surface hit (world.raycast NONE, FLOOR, WALL, OBSTACLE)

    @cached_property
    def edge(self) -> np.ndarray:
        """(64,) bool: a depth edge next to this zone (where the chip reports status 9)."""
        return _depth_edges(self.true_mm, self.kind, self.valid)


class ToFModel:
    """Casts the 64 zones from the robot pose and applies range limits, noise and dropouts."""

    def __init__(self, spec: ToFSpec, scene: RayScene, rng: np.random.Generator) -> None:
        self.spec = spec
        self.scene = scene
        self._rng = rng
        self._dirs = zone_directions(spec)
        self._limit = range_limits(spec)
        self._rot = np.eye(3)  # the yaw rotation, rewritten in place per frame

    def geometry(self, x: float, y: float, yaw: float) -> tuple[np.ndarray, np.ndarray]:
        """Exact range (inf if nothing) and surface kind of each zone at a robot pose."""
        c, s = math.cos(yaw), math.sin(yaw)
        sp = self.spec
        rot = self._rot  # [[c, -s, 0], [s, c, 0], [0, 0, 1]]
        rot[0, 0] = c
        rot[0, 1] = -s
        rot[1, 0] = s
        rot[1, 1] = c
        return cast_from(self.scene, float(x + c * sp.x_mm - s * sp.y_mm),
                         float(y + s * sp.x_mm + c * sp.y_mm), float(sp.z_mm), self._dirs @ rot.T)

    def read(self, x: float, y: float, yaw: float, noise: bool | None = None) -> ToFReading:
        """One frame at a robot pose; `noise` overrides the scenario's switch."""
        sp = self.spec
        true, kind = self.geometry(x, y, yaw)
        finite = np.isfinite(true)
        safe = np.where(finite, true, 0.0)
        sigma = np.where(safe <= NEAR_LIMIT_MM, sp.sigma_near_mm, sp.sigma_rel * safe)
        valid = finite & (true >= sp.min_range_mm) & (true <= self._limit)
        if sp.noise if noise is None else noise:
            dist = np.maximum(safe + sigma * self._rng.standard_normal(ZONES), 0.0)
            ramp = (safe / self._limit - DROPOUT_START) / (1 - DROPOUT_START)
            np.minimum(np.maximum(ramp, 0.0, out=ramp), 1.0, out=ramp)  # clip to [0, 1]
            valid &= self._rng.random(ZONES) >= sp.dropout * ramp
        else:
            dist = safe
        return ToFReading(np.where(valid, dist, 0.0), valid, true, sigma, kind)


# 4-neighbour zone pairs (a, b): vertical (row below, row above), then horizontal
_ROWS, _COLS = np.divmod(np.arange(ZONES), 8)
_PAIR_A = np.concatenate([np.flatnonzero(_ROWS > 0), np.flatnonzero(_COLS > 0)])
_PAIR_B = np.concatenate([np.flatnonzero(_ROWS < 7), np.flatnonzero(_COLS < 7)])


def _depth_edges(true: np.ndarray, kind: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Zones next to a valid 4-neighbour on another kind of surface at a range step of more
    than EDGE_RATIO (where a real zone sees two targets)."""
    edge = np.zeros(ZONES, bool)
    other = np.flatnonzero(kind[_PAIR_A] != kind[_PAIR_B])  # pairs on different surfaces
    if len(other):
        a, b = _PAIR_A[other], _PAIR_B[other]
        r = np.where(valid, true, np.nan)
        ra, rb = r[a], r[b]
        with np.errstate(invalid="ignore"):
            step = np.abs(ra - rb) > EDGE_RATIO * np.fmin(ra, rb)
        edge[a[step]] = True
        edge[b[step]] = True
    return edge & valid
