"""Camera truth: grayscale frames of the arena rendered with OpenCV from the camera pose.

Intrinsics are the firmware's (svc-vision.md §5.1): f = (W/2) / tan(fov_h/2), i.e. 80 / tan 33 deg
at 160 px, scaled with the width; principal point at the image centre; pixel coordinates have
(0, 0) at the top-left corner of the first pixel. The firmware turns the sensor's horizontal
mirror on because the module is mounted mirrored, so with `hmirror=True` (the default) frames are
the true, non-mirrored view; `hmirror=False` gives the raw mirrored view. Surfaces are drawn far
to near (floor, walls, wall tags, then obstacles with their tags), supersampled and area-averaged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from world import tag16h5
from world.arena import Arena, Tag
from world.scenario import CameraSpec

NEAR_MM = 5.0
SUBPIXEL_BITS = 4
WALL_LIGHT = (1.0, 0.9, 0.82, 0.94)  # per-wall brightness factors so corners show
LIGHT_DIR = (math.sqrt(0.5), math.sqrt(0.5))  # horizontal light for obstacle faces
ATTACH_MM = 3.0  # a tag this close to an obstacle's surface is drawn with that obstacle
_TEX_CORNERS = np.array([[-0.5, -0.5], [7.5, -0.5], [7.5, 7.5], [-0.5, 7.5]], np.float32)


def intrinsics(width: int, height: int, fov_h_deg: float = 66.0) -> tuple[float, float, float]:
    """Focal length and principal point (f, cx, cy) in pixels for a frame size."""
    return (width / 2) / math.tan(math.radians(fov_h_deg) / 2), width / 2, height / 2


@dataclass(frozen=True)
class CameraPose:
    """Camera origin in the world and the world-to-camera rotation (rows: right, down, forward)."""

    origin: np.ndarray
    rot: np.ndarray

    def to_camera(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) world points to camera coordinates (x right, y down, z forward)."""
        return (np.asarray(points, float) - self.origin) @ self.rot.T


class CameraModel:
    """Renders frames and projects points for a camera mounted on the robot."""

    def __init__(self, spec: CameraSpec, arena: Arena, rng: np.random.Generator) -> None:
        self.spec = spec
        self.arena = arena
        self._rng = rng
        g = spec.gain
        self._shade = {k: int(min(255, round(v * g))) for k, v in (
            ("background", spec.background_shade), ("floor", spec.floor_shade),
            ("wall", spec.wall_shade), ("white", spec.tag_white), ("black", spec.tag_black))}
        self._gain = g
        self._canvases: dict[tuple[int, int], np.ndarray] = {}
        self._textures = {t.id: tag16h5.texture(t.id, self._shade["white"], self._shade["black"])
                          for t in arena.tags}
        self._wall_tags, self._items = _painter_groups(arena)
        self._tag_corners = np.array([t.corners() for t in arena.tags]).reshape(-1, 4, 3)
        self._tag_centres = np.array([(t.x, t.y) for t in arena.tags]).reshape(-1, 2)
        self._tag_normals = np.array([t.normal for t in arena.tags]).reshape(-1, 2)
        self._tag_index = {id(t): i for i, t in enumerate(arena.tags)}
        a = arena
        self._floor = np.array([[0, 0, 0], [a.width, 0, 0], [a.width, a.height, 0],
                                [0, a.height, 0]], float).tolist()
        self._walls = [(np.array([[w.x0, w.y0, 0], [w.x1, w.y1, 0], [w.x1, w.y1, w.height],
                                  [w.x0, w.y0, w.height]], float).tolist(),
                        int(self._shade["wall"] * light))
                       for w, light in zip(a.walls, WALL_LIGHT, strict=False)]

    def pose(self, x: float, y: float, yaw: float) -> CameraPose:
        """Camera pose for a robot pose (mount offset rotated by the yaw, then pitch)."""
        sp = self.spec
        c, s = math.cos(yaw), math.sin(yaw)
        origin = np.array([x + c * sp.x_mm - s * sp.y_mm, y + s * sp.x_mm + c * sp.y_mm, sp.z_mm])
        p = math.radians(sp.pitch_deg)
        cp, sp_ = math.cos(p), math.sin(p)
        # rows: right, down (= forward x right), forward
        rot = np.array([[s, -c, 0.0], [sp_ * c, sp_ * s, -cp], [c * cp, s * cp, sp_]])
        return CameraPose(origin, rot)

    def project(self, points: np.ndarray, pose: CameraPose, width: int = 160,
                height: int = 120) -> tuple[np.ndarray, np.ndarray]:
        """Pixel coordinates (N, 2) (corner-origin convention) and depth (N,) of world points."""
        f, cx, cy = intrinsics(width, height, self.spec.fov_h_deg)
        pc = pose.to_camera(points)
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = np.stack([cx + f * pc[:, 0] / pc[:, 2], cy + f * pc[:, 1] / pc[:, 2]], 1)
        return uv, pc[:, 2]

    def render(self, x: float, y: float, yaw: float, width: int = 160, height: int = 120, *,
               yaw_rate: float = 0.0, hmirror: bool = True, vflip: bool = False) -> np.ndarray:
        """A uint8 grayscale frame (height, width) seen from the robot pose."""
        sp = self.spec
        ss = max(1, round(sp.supersample * 160 / width))
        f, cx, cy = intrinsics(width * ss, height * ss, sp.fov_h_deg)
        pose = self.pose(x, y, yaw)
        canvas = self._canvas_for(height * ss, width * ss)
        draw = _Painter(canvas, pose, f, cx, cy)
        outlines = self._tag_outlines(draw)
        draw.polygon(self._floor, self._shade["floor"])
        for quad, shade in self._walls:
            draw.polygon(quad, shade)
        for tag in self._wall_tags:
            self._draw_tag(draw, tag, outlines)
        cam_xy = pose.origin[:2]
        for item in sorted(self._items, key=lambda it: -float(np.hypot(*(it.xy - cam_xy)))):
            self._draw_item(draw, item, pose, outlines)
        frame = canvas.copy() if ss == 1 else cv2.resize(canvas, (width, height),
                                                  interpolation=cv2.INTER_AREA)
        frame = self._sensor_effects(frame, yaw_rate, intrinsics(width, height, sp.fov_h_deg)[0])
        if not hmirror:
            frame = frame[:, ::-1]
        if vflip:
            frame = frame[::-1, :]
        return np.ascontiguousarray(frame)

    def _canvas_for(self, h: int, w: int) -> np.ndarray:
        """The supersampled canvas, filled with the background: one buffer reused per size (a
        fresh 480x360 array each frame is an mmap, page faults and an munmap)."""
        c = self._canvases.get((h, w))
        if c is None:
            c = self._canvases[(h, w)] = np.empty((h, w), np.uint8)
        c.fill(self._shade["background"])
        return c

    def _tag_outlines(self, draw: _Painter) -> dict[int, np.ndarray]:
        """Canvas outlines of the tags that face the camera and lie in front of it, by index
        (projected together: the same element-wise arithmetic as `_Painter.pixels`)."""
        if not len(self._tag_corners):
            return {}
        origin = draw.pose.origin
        facing = np.einsum("ij,ij->i", self._tag_normals, origin[:2] - self._tag_centres) > 0
        pc = draw.pose.to_camera(self._tag_corners.reshape(-1, 3)).reshape(-1, 4, 3)
        front = np.flatnonzero(facing & (pc[:, :, 2] >= NEAR_MM).all(axis=1))
        if not len(front):
            return {}
        sel = pc[front]
        z = sel[:, :, 2]
        px = np.stack([draw.cx + draw.f * sel[:, :, 0] / z - 0.5,
                       draw.cy + draw.f * sel[:, :, 1] / z - 0.5], 2)
        return dict(zip(front.tolist(), px, strict=True))

    def _draw_tag(self, draw: _Painter, tag: Tag, outlines: dict[int, np.ndarray]) -> None:
        """Draw one tag if it is visible."""
        px = outlines.get(self._tag_index[id(tag)])
        if px is not None:
            draw.warp(px, self._textures[tag.id])

    def _draw_item(self, draw: _Painter, item: _Item, pose: CameraPose,
                   outlines: dict[int, np.ndarray]) -> None:
        """An obstacle's visible faces and its tags, or a free-standing tag."""
        if item.faces is not None:
            for (poly, normal, shade), (pts, centre) in zip(item.faces, item.face_pts,
                                                            strict=True):
                if normal is None:  # top face
                    if pose.origin[2] > poly[0, 2]:
                        draw.polygon(pts, min(255, int(shade * self._gain * 1.05)))
                    continue
                if np.dot(normal, pose.origin[:2] - centre) > 0:
                    light = 0.75 + 0.25 * (normal[0] * LIGHT_DIR[0] + normal[1] * LIGHT_DIR[1])
                    draw.polygon(pts, min(255, int(shade * self._gain * light)))
        for tag in item.tags:
            self._draw_tag(draw, tag, outlines)

    def _sensor_effects(self, frame: np.ndarray, yaw_rate: float, f: float) -> np.ndarray:
        """Optional motion blur (from the yaw rate over the exposure) and brightness noise."""
        sp = self.spec
        if sp.motion_blur and sp.exposure_ms > 0:
            k = round(abs(yaw_rate) * sp.exposure_ms / 1000 * f)
            if k >= 2:
                frame = cv2.blur(frame, (k, 1))
        if sp.brightness_noise > 0:
            noisy = frame + self._rng.normal(0.0, sp.brightness_noise, frame.shape)
            frame = np.clip(np.rint(noisy), 0, 255).astype(np.uint8)
        return frame

    @staticmethod
    def jpeg(frame: np.ndarray, quality: int = 12) -> bytes:
        """JPEG bytes of a frame (quality 1..100, higher is better)."""
        ok, buf = cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
        if not ok:
            raise RuntimeError("JPEG encoding failed")
        return buf.tobytes()


class _Painter:
    """Draws clipped, projected polygons and perspective tags onto a supersampled canvas."""

    def __init__(self, canvas: np.ndarray, pose: CameraPose, f: float, cx: float,
                 cy: float) -> None:
        self.canvas, self.pose, self.f, self.cx, self.cy = canvas, pose, f, cx, cy
        self._origin, self._rot = pose.origin.tolist(), pose.rot.tolist()

    def polygon(self, world: list[list[float]], shade: int) -> None:
        """Fill a convex 3D polygon (vertex lists), clipped at the near plane (plain floats:
        tiny polygons)."""
        ox, oy, oz = self._origin
        (a0, a1, a2), (b0, b1, b2), (c0, c1, c2) = self._rot
        pc = []
        for x, y, z in world:
            dx, dy, dz = x - ox, y - oy, z - oz
            pc.append((a0 * dx + a1 * dy + a2 * dz, b0 * dx + b1 * dy + b2 * dz,
                       c0 * dx + c1 * dy + c2 * dz))
        pc = _clip_near(pc)
        if len(pc) < 3:
            return
        f, cx, cy, k = self.f, self.cx - 0.5, self.cy - 0.5, 1 << SUBPIXEL_BITS
        pts = np.array([(round((cx + f * x / z) * k), round((cy + f * y / z) * k))
                        for x, y, z in pc], np.int32)
        cv2.fillConvexPoly(self.canvas, pts, int(shade), cv2.LINE_8, SUBPIXEL_BITS)

    def warp(self, px: np.ndarray, texture: np.ndarray) -> None:
        """Warp a tag's 8x8 cell texture onto its outline `px` (TL, TR, BR, BL canvas pixels),
        straight into the canvas (pixels outside the tag stay as they are)."""
        h, w = self.canvas.shape
        pts = px.tolist()
        xs, ys = [p[0] for p in pts], [p[1] for p in pts]
        x0, y0 = max(0, math.floor(min(xs)) - 1), max(0, math.floor(min(ys)) - 1)
        x1 = min(w, math.ceil(max(xs)) + 2)
        y1 = min(h, math.ceil(max(ys)) + 2)
        if x1 <= x0 or y1 <= y0:
            return
        dst = np.array([(u - x0, v - y0) for u, v in pts], np.float32)
        m = cv2.getPerspectiveTransform(_TEX_CORNERS, dst)
        cv2.warpPerspective(texture, m, (x1 - x0, y1 - y0), dst=self.canvas[y0:y1, x0:x1],
                            flags=cv2.INTER_NEAREST, borderMode=cv2.BORDER_TRANSPARENT)


def _clip_near(pc: list[tuple[float, float, float]]) -> list[tuple[float, float, float]]:
    """Sutherland-Hodgman clip of a polygon (camera coordinates) to z >= NEAR_MM."""
    if all(p[2] >= NEAR_MM for p in pc):
        return pc
    out = []
    n = len(pc)
    for i in range(n):
        a, b = pc[i], pc[(i + 1) % n]
        if a[2] >= NEAR_MM:
            out.append(a)
        if (a[2] >= NEAR_MM) != (b[2] >= NEAR_MM):
            t = (NEAR_MM - a[2]) / (b[2] - a[2])
            out.append((a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]), NEAR_MM))
    return out


@dataclass
class _Item:
    """Something drawn in depth order: an obstacle (faces + attached tags) or a free tag."""

    xy: np.ndarray
    faces: list[tuple[np.ndarray, np.ndarray | None, int]] | None
    tags: list[Tag]
    face_pts: list[tuple[list[list[float]], np.ndarray]] = field(default_factory=list)

    def __post_init__(self) -> None:
        """Each face's vertices as plain lists and its centre's x, y (drawn every frame)."""
        self.face_pts = [(poly.tolist(), poly.mean(axis=0)[:2]) for poly, _, _ in self.faces or ()]


def _painter_groups(arena: Arena) -> tuple[list[Tag], list[_Item]]:
    """Split tags into wall tags, obstacle-attached tags and free tags; build obstacle faces."""
    items: list[_Item] = []
    for b in arena.boxes:
        items.append(_Item(np.array([b.x, b.y]), _prism_faces(b.corners(), b.height, b.shade), []))
    for c in arena.cylinders:
        items.append(_Item(np.array([c.x, c.y]), _prism_faces(c.polygon(), c.height, c.shade), []))
    wall_tags: list[Tag] = []
    near = _FootprintGrid(items)
    for tag in arena.tags:
        host = next((it for it in near.candidates(tag.x, tag.y) if _on_prism(tag, it)), None)
        if host is not None:
            host.tags.append(tag)
        elif _on_wall(tag, arena):
            wall_tags.append(tag)
        else:
            items.append(_Item(np.array([tag.x, tag.y]), None, [tag]))
    return wall_tags, items


class _FootprintGrid:
    """Obstacles bucketed by the grid cells their footprint (plus ATTACH_MM) covers, so that
    finding a tag's host looks at a few neighbours, not every obstacle: building the painter
    groups is linear in obstacles + tags instead of their product."""

    CELL_MM = 100.0

    def __init__(self, items: list[_Item]) -> None:
        self.cells: dict[tuple[int, int], list[int]] = {}
        self.items = items
        c = self.CELL_MM
        for i, it in enumerate(items):
            xy = np.vstack([poly[:, :2] for poly, normal, _ in it.faces if normal is not None])
            (x0, y0), (x1, y1) = xy.min(axis=0) - ATTACH_MM, xy.max(axis=0) + ATTACH_MM
            for gx in range(math.floor(x0 / c), math.floor(x1 / c) + 1):
                for gy in range(math.floor(y0 / c), math.floor(y1 / c) + 1):
                    self.cells.setdefault((gx, gy), []).append(i)

    def candidates(self, x: float, y: float) -> list[_Item]:
        """The obstacles whose footprint cell covers (x, y), in arena order (first wins)."""
        c = self.CELL_MM
        return [self.items[i] for i in self.cells.get((math.floor(x / c), math.floor(y / c)), ())]


def _prism_faces(footprint: np.ndarray, height: float,
                 shade: int) -> list[tuple[np.ndarray, np.ndarray | None, int]]:
    """Side faces (with outward normals) and the top face of a prism over a CCW footprint."""
    faces: list[tuple[np.ndarray, np.ndarray | None, int]] = []
    n = len(footprint)
    for i in range(n):
        a, b = footprint[i], footprint[(i + 1) % n]
        edge = b - a
        normal = np.array([edge[1], -edge[0]]) / np.hypot(*edge)
        faces.append((np.array([[a[0], a[1], 0], [b[0], b[1], 0], [b[0], b[1], height],
                                [a[0], a[1], height]]), normal, shade))
    faces.append((np.column_stack([footprint, np.full(n, height)]), None, shade))
    return faces


def _on_prism(tag: Tag, item: _Item) -> bool:
    """The tag centre lies on (within ATTACH_MM of) one of the item's side faces."""
    if item.faces is None:
        return False
    p = np.array([tag.x, tag.y])
    for poly, normal, _ in item.faces:
        if normal is None:
            continue
        a, b = poly[0, :2], poly[1, :2]
        t = float(np.clip(np.dot(p - a, b - a) / np.dot(b - a, b - a), 0, 1))
        if np.hypot(*(a + t * (b - a) - p)) <= ATTACH_MM:
            return True
    return False


def _on_wall(tag: Tag, arena: Arena) -> bool:
    """The tag centre lies on (within ATTACH_MM of) an arena wall."""
    return min(abs(tag.x), abs(tag.x - arena.width), abs(tag.y),
               abs(tag.y - arena.height)) <= ATTACH_MM
