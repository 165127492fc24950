"""Camera frames: intrinsics, mirroring, tags found by pupil-apriltags with firmware geometry."""

from __future__ import annotations

import dataclasses
import itertools
import math

import cv2
import numpy as np
import pytest

from services.drivers.aruco_lite import SafeDetector, make_detector
from tests.world.helpers import firmware_tag_geometry, make_world
from world import World, default_scenario, parse_scenario
from world.camera import WALL_LIGHT, intrinsics

BLACK_MM = 37.5  # the black square of the arena's 50 mm printed tags: what the firmware assumes


@pytest.fixture(scope="module")
def detector() -> SafeDetector:
    return make_detector()


def _detect(detector: SafeDetector, frame: np.ndarray) -> dict[int, np.ndarray]:
    return {d.tag_id: d.corners for d in detector.detect(frame) if d.hamming == 0}


def test_intrinsics_are_the_firmwares() -> None:
    f, cx, cy = intrinsics(160, 120)
    assert f == pytest.approx(80 / math.tan(math.radians(33)))
    assert f == pytest.approx(123.19, abs=0.01)
    assert (cx, cy) == (80, 60)
    assert intrinsics(320, 240)[0] == pytest.approx(2 * f)
    assert intrinsics(640, 480) == pytest.approx((4 * f, 320, 240))


def test_frame_format_and_orientation() -> None:
    w = World(default_scenario())
    frame = w.camera_frame()
    assert frame.shape == (120, 160) and frame.dtype == np.uint8
    assert w.camera_frame(320, 240).shape == (240, 320)
    assert w.camera_frame(640, 480).shape == (480, 640)
    cam = default_scenario().camera
    assert abs(float(frame[-5:].mean()) - cam.floor_shade) < 2  # floor at the bottom
    far_wall = int(cam.wall_shade * WALL_LIGHT[1])  # the x = W wall
    assert abs(float(frame[:5, 40:120].mean()) - far_wall) < 2  # and the far wall above


def test_mirroring_and_true_view(detector: SafeDetector) -> None:
    w = World(default_scenario())  # at (150, 177.5) facing +x: tag 2 is on the left (+y)
    true_view = w.camera_frame()
    raw = w.camera_frame(hmirror=False)
    assert np.array_equal(raw, true_view[:, ::-1])
    assert np.array_equal(w.camera_frame(vflip=True), true_view[::-1])
    found = _detect(detector, true_view)
    assert set(found) == {2, 3}
    assert found[2][:, 0].mean() < 80 < found[3][:, 0].mean()
    views = {v.id: v for v in w.tags_in_view()}
    assert views[2].bearing_deg < 0 < views[3].bearing_deg  # firmware az: positive right


def _grid() -> list[tuple[float, float, float]]:
    poses = [(x, y, yaw) for x, y, yaw in itertools.product((150.0, 250.0, 330.0),
                                                           (118.3, 177.5, 236.7),
                                                           (-15.0, 0.0, 15.0))]
    poses += [(x, y, yaw) for x, y, yaw in itertools.product((185.0, 277.5, 370.0),
                                                            (100.0, 150.0), (80.0, 100.0))]
    poses += [(x, y, yaw) for x, y, yaw in itertools.product((200.0, 300.0), (120.0, 240.0),
                                                            (180.0, 200.0))]
    return poses


def test_detection_range_and_bearing_over_a_grid_of_poses(detector: SafeDetector) -> None:
    w = World(default_scenario())
    f, cx, cy = intrinsics(160, 120)
    checked = 0
    for x, y, yaw in _grid():
        w.set_pose(x, y, math.radians(yaw))
        views = {v.id: v for v in w.tags_in_view()}
        found = _detect(detector, w.camera_frame())
        assert set(found) <= set(views), (x, y, yaw, found.keys(), views.keys())
        for tag_id, v in views.items():
            if v.edge_px >= 10 and abs(v.yaw_deg) < 45 and v.margin_px > v.edge_px / 6 + 1:
                assert tag_id in found, (x, y, yaw, tag_id, v)
        for tag_id, corners in found.items():
            v = views[tag_id]
            az, dist, _ = firmware_tag_geometry(corners, f, cx, cy, BLACK_MM)
            assert az == pytest.approx(v.bearing_deg, abs=1.0), (x, y, yaw, tag_id)
            # a pinhole range from the vertical edges: the tag's depth along the optical axis
            assert dist == pytest.approx(v.depth_mm, rel=0.03), (x, y, yaw, tag_id)
            if abs(v.bearing_deg) <= 15:
                assert dist == pytest.approx(v.distance_mm, rel=0.05), (x, y, yaw, tag_id)
            checked += 1
    assert checked >= 60


@pytest.mark.parametrize("angle", [40.0, -40.0])
def test_oblique_tag_yaw_sign_and_size(detector: SafeDetector, angle: float) -> None:
    """Seen 40 degrees off its normal, the tag's foreshortening gives the firmware's yaw."""
    w = World(default_scenario())
    tag_id = 3 if angle > 0 else 2  # on the x = W wall, facing -x
    tag = w.arena.tag(tag_id)
    a = math.radians(180.0 - angle)  # direction from the tag to the camera (left of it: +y)
    cam = (tag.x + 200 * math.cos(a), tag.y + 200 * math.sin(a))
    heading = a + math.pi
    w.set_pose(cam[0] - 55 * math.cos(heading), cam[1] - 55 * math.sin(heading), heading)
    view = next(v for v in w.tags_in_view() if v.id == tag_id)
    # seen from its left, the tag's left edge is nearer: negative, as the firmware's sign
    assert view.yaw_deg == pytest.approx(-angle, abs=1e-6) and abs(view.bearing_deg) < 1e-6
    f, cx, cy = intrinsics(160, 120)
    corners = _detect(detector, w.camera_frame())[tag_id]
    az, dist, tag_yaw = firmware_tag_geometry(corners, f, cx, cy, BLACK_MM)
    assert tag_yaw == pytest.approx(-angle, abs=8.0)
    assert dist == pytest.approx(200.0, rel=0.03)


@pytest.mark.parametrize("size", [(320, 240), (640, 480)])
def test_larger_frames_use_scaled_intrinsics(detector: SafeDetector,
                                             size: tuple[int, int]) -> None:
    w = World(default_scenario())
    w.set_pose(250.0, 150.0, math.radians(10))
    f, cx, cy = intrinsics(*size)
    found = _detect(detector, w.camera_frame(*size))
    views = {v.id: v for v in w.tags_in_view()}
    assert set(found) == set(views) == {2, 3}
    for tag_id, corners in found.items():
        az, dist, _ = firmware_tag_geometry(corners, f, cx, cy, BLACK_MM)
        assert az == pytest.approx(views[tag_id].bearing_deg, abs=0.5)
        assert dist == pytest.approx(views[tag_id].depth_mm, rel=0.02)


def test_obstacles_occlude_tags(detector: SafeDetector) -> None:
    blocker = '[[obstacles]]\nkind = "box"\nx_mm = 420\ny_mm = 118.3\nwidth_mm = 30\n' \
              'depth_mm = 60\nheight_mm = 150'
    text = default_scenario_text().replace("[robot]", blocker + "\n[robot]")
    w = World(parse_scenario(text, "occluded"))
    w.set_pose(150.0, 150.0, 0.0)
    ids = {v.id for v in w.tags_in_view()}
    assert 3 not in ids and 2 in ids
    assert set(_detect(detector, w.camera_frame())) == {2}


def test_extra_tag_on_an_obstacle_face(detector: SafeDetector) -> None:
    extra = '[[obstacles]]\nkind = "box"\nx_mm = 400\ny_mm = 177.5\nwidth_mm = 40\n' \
            'depth_mm = 80\nheight_mm = 100\n[[tags]]\nid = 17\nx_mm = 380\ny_mm = 177.5\n' \
            'face_deg = 180\nz_mm = 50\n'
    text = default_scenario_text().replace("[robot]", extra + "\n[robot]")
    w = World(parse_scenario(text, "box tag"))
    w.set_pose(150.0, 177.5, 0.0)
    assert 17 in {v.id for v in w.tags_in_view()}
    assert 17 in _detect(detector, w.camera_frame())


def test_jpeg() -> None:
    w = World(default_scenario())
    data = w.camera_jpeg()
    assert data[:2] == b"\xff\xd8" and data[-2:] == b"\xff\xd9"
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_GRAYSCALE)
    assert img.shape == (120, 160)
    assert np.abs(img.astype(int) - w.camera_frame()).mean() < 12
    assert len(w.camera_jpeg(quality=90)) > len(data)


def test_brightness_noise_and_motion_blur_options() -> None:
    base = default_scenario()
    plain = World(base).camera_frame().astype(float)
    noisy_sc = dataclasses.replace(base, camera=dataclasses.replace(base.camera,
                                                                    brightness_noise=3.0))
    noisy = World(noisy_sc).camera_frame().astype(float)
    assert (noisy - plain).std() == pytest.approx(3.0, rel=0.15)
    blur_sc = dataclasses.replace(base, camera=dataclasses.replace(base.camera,
                                                                   motion_blur=True))
    w = World(blur_sc)
    assert np.array_equal(w.camera_frame(), plain.astype(np.uint8))  # still: no blur
    cam = w.camera
    moving = cam.render(150.0, 177.5, 0.0, yaw_rate=3.0)  # 3 rad/s x 10 ms x 123 px = 3.7 px
    assert not np.array_equal(moving, plain.astype(np.uint8))
    assert np.abs(np.diff(moving.astype(int), axis=1)).mean() < np.abs(
        np.diff(plain, axis=1)).mean()


def test_frames_are_rendered_only_when_something_changed(monkeypatch: pytest.MonkeyPatch) -> None:
    w = make_world()
    calls = []
    render = w.camera.render
    monkeypatch.setattr(w.camera, "render", lambda *a, **k: calls.append(1) or render(*a, **k))
    a = w.camera_frame()
    a[:] = 0  # the caller owns its copy
    w.advance_to(1_000_000_000)  # standing still
    b = w.camera_frame()
    assert len(calls) == 1 and b.any()
    w.set_motor_duties((1, -1, 1, -1))
    w.advance_to(1_100_000_000)
    w.camera_frame()
    assert len(calls) == 2


def default_scenario_text() -> str:
    from importlib import resources
    return resources.files("world").joinpath("default_scenario.toml").read_text()
