"""The arena: walls, static obstacles and AprilTags, built from a scenario; its pymunk shapes.

Frame: x along the arena width (0..W), y along its height (0..H), z up, angles CCW from +x.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import pymunk

from world.scenario import ArenaSpec, ObstacleSpec, Scenario, TagSpec
from world.tag16h5 import BORDER_CELLS, TOTAL_CELLS

# PoseService.applyArenaLayout (svc-lidar-pose.md §6.8): id, x / W, y / H, face direction (deg)
FIRMWARE_LAYOUT: tuple[tuple[int, float, float, float], ...] = (
    (0, 1 / 3, 1.0, 270.0),
    (1, 2 / 3, 1.0, 270.0),
    (2, 1.0, 2 / 3, 180.0),
    (3, 1.0, 1 / 3, 180.0),
    (4, 2 / 3, 0.0, 90.0),
    (5, 1 / 3, 0.0, 90.0),
    (6, 0.0, 1 / 3, 0.0),
    (7, 0.0, 2 / 3, 0.0),
)
WALL_THICKNESS_MM = 50.0  # of the static collision boxes outside the arena
CYLINDER_SIDES = 24  # polygon used to render cylinders


@dataclass(frozen=True)
class Tag:
    """A tag on a vertical surface: centre, outward face direction, printed (outer) size."""

    id: int
    x: float
    y: float
    z: float
    face_rad: float
    size: float

    @property
    def black_size(self) -> float:
        """Edge of the black square a detector measures (6 of the 8 printed cells)."""
        return self.size * BORDER_CELLS / TOTAL_CELLS

    @property
    def normal(self) -> tuple[float, float]:
        """Unit outward normal of the tag face (horizontal)."""
        return math.cos(self.face_rad), math.sin(self.face_rad)

    def corners(self, edge: float | None = None) -> np.ndarray:
        """(4, 3) corners TL, TR, BR, BL as seen facing the tag, for a square of `edge` mm."""
        half = (self.size if edge is None else edge) / 2
        nx, ny = self.normal
        rx, ry = -ny, nx  # the viewer's right when looking at the face (along -normal)
        c = np.array([self.x, self.y, self.z])
        right = np.array([rx, ry, 0.0]) * half
        up = np.array([0.0, 0.0, half])
        return np.array([c - right + up, c + right + up, c + right - up, c - right - up])


@dataclass(frozen=True)
class Wall:
    """Inner face of an arena wall from (x0, y0) to (x1, y1), arena interior on its left."""

    x0: float
    y0: float
    x1: float
    y1: float
    height: float


@dataclass(frozen=True)
class Box:
    """A static box obstacle: centre, size along its own axes, yaw, height, grey shade."""

    x: float
    y: float
    width: float
    depth: float
    yaw: float
    height: float
    shade: int

    def corners(self) -> np.ndarray:
        """(4, 2) footprint corners, counter-clockwise."""
        return np.array(self.corner_points)

    @cached_property
    def corner_points(self) -> tuple[tuple[float, float], ...]:
        """Footprint corners, counter-clockwise, as plain floats."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        hw, hd = self.width / 2, self.depth / 2
        local = ((hw, -hd), (hw, hd), (-hw, hd), (-hw, -hd))
        return tuple((self.x + c * u - s * v, self.y + s * u + c * v) for u, v in local)


@dataclass(frozen=True)
class Cylinder:
    """A static cylinder obstacle: centre, radius, height, grey shade."""

    x: float
    y: float
    radius: float
    height: float
    shade: int

    def polygon(self, sides: int = CYLINDER_SIDES) -> np.ndarray:
        """(sides, 2) footprint polygon, counter-clockwise (for rendering)."""
        a = np.arange(sides) * (2 * math.pi / sides)
        return np.stack([self.x + self.radius * np.cos(a), self.y + self.radius * np.sin(a)], 1)


@dataclass(frozen=True)
class Arena:
    """Everything static in the world."""

    width: float
    height: float
    wall_height: float
    walls: tuple[Wall, ...]
    boxes: tuple[Box, ...]
    cylinders: tuple[Cylinder, ...]
    tags: tuple[Tag, ...]

    @classmethod
    def from_scenario(cls, scenario: Scenario) -> Arena:
        """Build the arena of a scenario (layout tags with overrides, then extra tags)."""
        a = scenario.arena
        w, h, wh = a.width_mm, a.height_mm, a.wall_height_mm
        walls = (Wall(0, 0, w, 0, wh), Wall(w, 0, w, h, wh), Wall(w, h, 0, h, wh),
                 Wall(0, h, 0, 0, wh))
        boxes = tuple(_box(o) for o in scenario.obstacles if o.kind == "box")
        cylinders = tuple(Cylinder(o.x_mm, o.y_mm, o.radius_mm, o.height_mm, o.shade)
                          for o in scenario.obstacles if o.kind == "cylinder")
        tags = layout_tags(a) + tuple(_extra_tag(t, a) for t in scenario.tags)
        return cls(w, h, wh, walls, boxes, cylinders, tags)

    def tag(self, tag_id: int) -> Tag:
        """The first tag with this id."""
        return next(t for t in self.tags if t.id == tag_id)

    def add_to_space(self, space: pymunk.Space, friction: float) -> None:
        """Add walls (thick boxes outside the arena) and obstacles as static shapes."""
        body = space.static_body
        t, w, h = WALL_THICKNESS_MM, self.width, self.height
        outer = (((-t, -t), (w + t, 0)), ((w, -t), (w + t, h + t)),
                 ((-t, h), (w + t, h + t)), ((-t, -t), (0, h + t)))
        shapes: list[pymunk.Shape] = []
        for (x0, y0), (x1, y1) in outer:
            shapes.append(pymunk.Poly(body, [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]))
        shapes += [pymunk.Poly(body, [tuple(p) for p in b.corners()]) for b in self.boxes]
        shapes += [pymunk.Circle(body, c.radius, (c.x, c.y)) for c in self.cylinders]
        for s in shapes:
            s.friction = friction
        space.add(*shapes)


def layout_tags(a: ArenaSpec) -> tuple[Tag, ...]:
    """The firmware's eight wall tags (or none), with the scenario's overrides applied."""
    if a.layout == "none":
        base: dict[int, Tag] = {}
    else:
        base = {i: Tag(i, fx * a.width_mm, fy * a.height_mm, a.tag_z_mm, math.radians(face),
                       a.tag_size_mm) for i, fx, fy, face in FIRMWARE_LAYOUT}
    for o in a.tags:
        if not o.enabled:
            base.pop(o.id, None)
            continue
        old = base.get(o.id)
        if old is None and None in (o.x_mm, o.y_mm, o.face_deg):
            continue  # nothing to override and not enough to define a new tag
        base[o.id] = Tag(
            o.id,
            o.x_mm if o.x_mm is not None else old.x,  # type: ignore[union-attr]
            o.y_mm if o.y_mm is not None else old.y,  # type: ignore[union-attr]
            o.z_mm if o.z_mm is not None else (old.z if old else a.tag_z_mm),
            math.radians(o.face_deg) if o.face_deg is not None else old.face_rad,  # type: ignore
            o.size_mm if o.size_mm is not None else (old.size if old else a.tag_size_mm),
        )
    return tuple(base[i] for i in sorted(base))


def _extra_tag(t: TagSpec, a: ArenaSpec) -> Tag:
    """An extra tag from [[tags]], with the arena's default height and size."""
    return Tag(t.id, t.x_mm, t.y_mm, t.z_mm if t.z_mm is not None else a.tag_z_mm,
               math.radians(t.face_deg), t.size_mm if t.size_mm is not None else a.tag_size_mm)


def _box(o: ObstacleSpec) -> Box:
    """A box obstacle from its scenario entry."""
    return Box(o.x_mm, o.y_mm, o.width_mm, o.depth_mm, math.radians(o.yaw_deg), o.height_mm,
               o.shade)


def clearance(arena: Arena, x: float, y: float) -> float:
    """Distance in mm from a point inside the arena to the nearest wall or obstacle (2D)."""
    best = min(x, arena.width - x, y, arena.height - y)
    for c in arena.cylinders:
        best = min(best, math.hypot(x - c.x, y - c.y) - c.radius)
    for b in arena.boxes:
        best = min(best, _polygon_distance(b.corner_points, x, y))
    return best


def _polygon_distance(poly: tuple[tuple[float, float], ...], x: float, y: float) -> float:
    """Distance from a point to a convex CCW polygon (0 inside)."""
    inside = True
    best = math.inf
    n = len(poly)
    for i in range(n):
        ax, ay = poly[i]
        bx, by = poly[(i + 1) % n]
        ex, ey = bx - ax, by - ay
        if ex * (y - ay) - ey * (x - ax) < 0:
            inside = False
        t = max(0.0, min(1.0, ((x - ax) * ex + (y - ay) * ey) / (ex * ex + ey * ey)))
        best = min(best, math.hypot(x - ax - t * ex, y - ay - t * ey))
    return 0.0 if inside else best
