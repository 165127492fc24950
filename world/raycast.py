"""Vectorised 3D ray casting against the arena: vertical faces, cylinders, obstacle tops, floor.

Analytic intersections in numpy (many rays against all surfaces at once) are much faster than
pymunk segment queries and also give the hit height, which a 2D physics space cannot.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from world.arena import Arena

NONE, FLOOR, WALL, OBSTACLE = 0, 1, 2, 3  # what a ray hit
_EPS = 1e-6
_KIND8 = tuple(np.int8(k) for k in (NONE, FLOOR, WALL, OBSTACLE))  # int8 scalars for np.where


@dataclass(frozen=True)
class RayScene:
    """The arena's surfaces as flat arrays, ready for broadcasting."""

    room: tuple[float, float, float]  # arena width, height, wall height (walls: x, y = 0, W, H)
    seg_p: np.ndarray  # (S, 2) segment start
    seg_e: np.ndarray  # (S, 2) segment vector
    seg_h: np.ndarray  # (S,) top height (bottom is the floor)
    circ_c: np.ndarray  # (C, 2)
    circ_r: np.ndarray  # (C,)
    circ_h: np.ndarray  # (C,)
    box_c: np.ndarray  # (B, 2)
    box_cs: np.ndarray  # (B, 2) cos, sin of the yaw
    box_half: np.ndarray  # (B, 2) half width, half depth
    box_h: np.ndarray  # (B,)

    @classmethod
    def from_arena(cls, arena: Arena) -> RayScene:
        """Flatten box faces, cylinders and box tops into arrays; the room stays analytic."""
        p, e, h = [], [], []
        for b in arena.boxes:
            corners = b.corners()
            for i in range(4):
                a, c = corners[i], corners[(i + 1) % 4]
                p.append(tuple(a))
                e.append(tuple(c - a))
                h.append(b.height)
        cyl = arena.cylinders
        return cls(
            room=(arena.width, arena.height, arena.wall_height),
            seg_p=np.array(p, float).reshape(-1, 2), seg_e=np.array(e, float).reshape(-1, 2),
            seg_h=np.array(h, float),
            circ_c=np.array([(c.x, c.y) for c in cyl], float).reshape(-1, 2),
            circ_r=np.array([c.radius for c in cyl], float),
            circ_h=np.array([c.height for c in cyl], float),
            box_c=np.array([(b.x, b.y) for b in arena.boxes], float).reshape(-1, 2),
            box_cs=np.array([(math.cos(b.yaw), math.sin(b.yaw)) for b in arena.boxes],
                            float).reshape(-1, 2),
            box_half=np.array([(b.width / 2, b.depth / 2) for b in arena.boxes],
                              float).reshape(-1, 2),
            box_h=np.array([b.height for b in arena.boxes], float),
        )


def cast(scene: RayScene, origin: np.ndarray, dirs: np.ndarray,
         floor: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Range along each unit ray (N, 3) from `origin` to the first surface (inf if none) and
    the kind of surface hit (NONE, FLOOR, WALL, OBSTACLE)."""
    return cast_from(scene, float(origin[0]), float(origin[1]), float(origin[2]), dirs, floor)


def cast_from(scene: RayScene, ox: float, oy: float, oz: float, dirs: np.ndarray,
              floor: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """`cast` from the origin (ox, oy, oz) given as floats."""
    dx, dy, dz = dirs[:, 0:1], dirs[:, 1:2], dirs[:, 2:3]
    with np.errstate(divide="ignore", invalid="ignore"):
        best, kind = _room(scene.room, ox, oy, oz, dirs, floor)
        if len(scene.seg_h):
            ex, ey = scene.seg_e[:, 0], scene.seg_e[:, 1]
            wx, wy = scene.seg_p[:, 0] - ox, scene.seg_p[:, 1] - oy
            denom = dx * ey - dy * ex
            t = (wx * ey - wy * ex) / denom
            u = (wx * dy - wy * dx) / denom
            z = oz + t * dz
            ok = (t > _EPS) & (u >= 0) & (u <= 1) & (z >= 0) & (z <= scene.seg_h)
            _take(best, kind, np.where(ok, t, np.inf), OBSTACLE)
        if len(scene.circ_r):
            mx, my = ox - scene.circ_c[:, 0], oy - scene.circ_c[:, 1]
            a = dx * dx + dy * dy
            b = 2 * (dx * mx + dy * my)
            c = mx * mx + my * my - scene.circ_r**2
            disc = b * b - 4 * a * c
            t = (-b - np.sqrt(disc)) / (2 * a)
            z = oz + t * dz
            ok = (disc >= 0) & (a > 1e-12) & (c > 0) & (t > _EPS) & (z >= 0) & (z <= scene.circ_h)
            _take(best, kind, np.where(ok, t, np.inf), OBSTACLE)
        if len(scene.box_h):
            t = (scene.box_h - oz) / dz
            px, py = ox + t * dx - scene.box_c[:, 0], oy + t * dy - scene.box_c[:, 1]
            cs, sn = scene.box_cs[:, 0], scene.box_cs[:, 1]
            lx, ly = cs * px + sn * py, -sn * px + cs * py
            ok = (dz < 0) & (oz > scene.box_h) & (t > _EPS) \
                & (np.abs(lx) <= scene.box_half[:, 0]) & (np.abs(ly) <= scene.box_half[:, 1])
            _take(best, kind, np.where(ok, t, np.inf), OBSTACLE)
        if len(scene.circ_r):
            t = (scene.circ_h - oz) / dz
            px, py = ox + t * dx - scene.circ_c[:, 0], oy + t * dy - scene.circ_c[:, 1]
            ok = (dz < 0) & (oz > scene.circ_h) & (t > _EPS) & (px * px + py * py
                                                                <= scene.circ_r**2)
            _take(best, kind, np.where(ok, t, np.inf), OBSTACLE)
    return best, kind


def _room(room: tuple[float, float, float], ox: float, oy: float, oz: float, dirs: np.ndarray,
          floor: bool) -> tuple[np.ndarray, np.ndarray]:
    """First hit with the arena's walls (seen from inside) or the floor, per ray (N, 3)."""
    width, height, wall_h = room
    d = np.ascontiguousarray(dirs.T)
    dxy, dz = d[:2], d[2]
    pos = dxy > 0
    # per axis (rows x, y): the wall ahead (width or height when positive, 0 when negative);
    # none along a zero component
    ahead = np.where(pos, np.array(((width - ox,), (height - oy,))), np.array(((-ox,), (-oy,))))
    txy = np.where(pos | (dxy < 0), ahead / dxy, np.inf)
    t = np.minimum(txy[0], txy[1])
    z = oz + t * dz
    wall = (z >= 0) & (z <= wall_h) & (t > 0)
    best = np.where(wall, t, np.inf)
    kind = np.where(wall, _KIND8[WALL], _KIND8[NONE])
    if floor:
        tf = np.where(dz < 0, -oz / dz, np.inf)
        hit = tf < best
        best = np.where(hit, tf, best)
        kind[hit] = FLOOR
    return best, kind


def _take(best: np.ndarray, kind: np.ndarray, t: np.ndarray, what: int) -> None:
    """Fold candidate ranges (N, K) into the running best range and kind, in place."""
    tmin = t.min(axis=1)
    hit = tmin < best
    best[hit] = tmin[hit]
    kind[hit] = what
