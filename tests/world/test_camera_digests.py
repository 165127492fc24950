"""Camera renders are pinned byte for byte: speed work on the painter must not change a pixel.

The frames feed pupil-apriltags and so the firmware's pose: a changed pixel can change a
detection and the robot run's event hash. The poses cover the default arena's tags head-on and
oblique, a tag clipped by the near plane, obstacles with tags on their faces and tops seen from
above, larger frame sizes, the raw mirrored view, and the sensor options.
"""

from __future__ import annotations

import dataclasses
import hashlib

import pytest

from world import World, default_scenario, parse_scenario
from world.camera import CameraModel

OBSTACLES = """
[[obstacles]]
kind = "box"
x_mm = 400
y_mm = 177.5
width_mm = 40
depth_mm = 80
height_mm = 100
yaw_deg = 20
[[obstacles]]
kind = "cylinder"
x_mm = 250
y_mm = 260
radius_mm = 25
height_mm = 60
[[tags]]
id = 17
x_mm = 380
y_mm = 177.5
face_deg = 180
z_mm = 50
[[tags]]
id = 9
x_mm = 300
y_mm = 90
face_deg = 90
z_mm = 40
"""

# (scenario, x, y, yaw rad, width, height, keyword options) -> sha256 prefix of the frame bytes
CASES = [
    ('default', 299.72102522119263, 163.91665469402548, -0.057590187700510644, 160, 120, {},
     '9eab6df458ccf405'),
    ('default', 330.4472257422442, 154.12675619430865, 0.17686293287296903, 160, 120, {},
     'd8dd072691b386a3'),
    ('default', 308.22052598410977, 137.11497457648966, 1.483213494156349, 160, 120, {},
     'cb2598d2ee8dbbe9'),
    ('default', 315.4877010093862, 204.71964181044123, 1.2777009582834127, 160, 120, {},
     '63af98ac3f6aea03'),
    ('default', 312.3009699547184, 222.4323847891348, 1.0776462929243664, 160, 120, {},
     '8ef52d4b36370c13'),
    ('default', 295.79528250205954, 204.26974708964082, 0.9798949548992749, 160, 120, {},
     '933840ea0828422a'),
    ('default', 313.82832378630815, 208.67686449707622, -0.19780500683753147, 160, 120, {},
     'ffc3d463275e3188'),
    ('default', 197.059364925034, 232.2013069782802, -0.22357782972450502, 160, 120, {},
     '0afc70b839057df8'),
    ('default', 187.5328917242772, 229.0695908009819, 0.32133523936863767, 160, 120, {},
     'dfad966b21e5654e'),
    ('default', 150.0, 177.5, 0.0, 160, 120, {},
     'f889b0e9b9851889'),
    ('default', 400.0, 100.0, 0.7, 160, 120, {},
     'ec3e17de79b75f1a'),
    ('default', 60.0, 60.0, -2.4, 160, 120, {},
     '6c29831bacfb7534'),
    ('default', 500.0, 300.0, 2.0, 160, 120, {},
     'a6841f7b13409716'),
    ('default', 540.0, 177.5, 0.0, 160, 120, {},
     'c4d6a8c87ca50b02'),
    ('default', 20.0, 340.0, -0.8, 160, 120, {},
     'ac688090462b0bee'),
    ('default', 277.5, 177.5, 1.5707963267948966, 160, 120, {},
     '691528caaad876ef'),
    ('default', 150.0, 177.5, 0.1, 320, 240, {},
     '2faf7f5f6220e5c0'),
    ('default', 150.0, 177.5, 0.1, 640, 480, {},
     '3d845997712ede99'),
    ('default', 150.0, 177.5, 0.1, 160, 120, {'hmirror': False, 'vflip': True},
     '25c18e85b6434ff3'),
    ('obstacles', 150.0, 177.5, 0.0, 160, 120, {},
     'ed8b235350e186ae'),
    ('obstacles', 330.0, 177.5, 0.0, 160, 120, {},
     'a0e9b7e0c35b3909'),
    ('obstacles', 250.0, 150.0, 1.4, 160, 120, {},
     'a92d1c9fa6eb0f78'),
    ('obstacles', 480.0, 250.0, 3.5, 160, 120, {},
     '4781d4029621dd25'),
    ('obstacles', 240.0, 220.0, 1.57, 160, 120, {},
     '417f729b89b00b2d'),
    ('obstacles', 100.0, 80.0, 0.3, 160, 120, {},
     '59cc78e5483dadd8'),
    ('noisy', 150.0, 177.5, 0.0, 160, 120, {'yaw_rate': 3.0},
     'da46fe928b2dd5f1'),
]


def _world(name: str) -> World:
    base = default_scenario()
    if name == "default":
        return World(base)
    if name == "obstacles":
        from tests.world.test_camera import default_scenario_text
        text = default_scenario_text().replace("[robot]", OBSTACLES + "\n[robot]")
        return World(parse_scenario(text, "obstacles"))
    if name == "noisy":
        return World(dataclasses.replace(base, camera=dataclasses.replace(
            base.camera, brightness_noise=3.0, motion_blur=True)))
    raise ValueError(name)


def _digest(cam: CameraModel, x: float, y: float, yaw: float, w: int, h: int,
            kw: dict) -> str:
    return hashlib.sha256(cam.render(x, y, yaw, w, h, **kw).tobytes()).hexdigest()[:16]


@pytest.mark.parametrize("case", CASES, ids=lambda c: f"{c[0]}-{c[1]:g}-{c[2]:g}-{c[3]:g}-{c[4]}")
def test_render_is_pinned(case: tuple) -> None:
    name, x, y, yaw, w, h, kw, want = case
    assert _digest(_world(name).camera, x, y, yaw, w, h, kw) == want
