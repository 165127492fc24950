"""ToF truth: zone order, geometry against walls, floor and obstacles, noise and dropouts."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.world.helpers import make_world
from world import World, default_scenario
from world.raycast import FLOOR, OBSTACLE, WALL
from world.tof_rays import range_limits, zone_angles

STEP = math.radians(45 / 8)


def _zone_ray(zone: int, yaw: float) -> np.ndarray:
    """Independent model of a zone ray in the world: row 0 up, col 0 right."""
    row, col = divmod(zone, 8)
    theta, alpha = (3.5 - row) * STEP, (col - 3.5) * STEP
    a = yaw + alpha
    return np.array([math.cos(theta) * math.cos(a), math.cos(theta) * math.sin(a),
                     math.sin(theta)])


def _expected_in_box_room(x: float, y: float, yaw: float, width: float, height: float,
                          wall_h: float) -> np.ndarray:
    """Range per zone inside an empty rectangular room with walls of height wall_h."""
    sx, sy, sz = x + 40 * math.cos(yaw), y + 40 * math.sin(yaw), 50.0
    out = np.full(64, np.inf)
    for z in range(64):
        d = _zone_ray(z, yaw)
        cands = []
        if d[2] < 0:
            cands.append(-sz / d[2])
        for coord, lim, comp in ((sx, width, d[0]), (sy, height, d[1])):
            for wall in (0.0, lim):
                if abs(comp) > 1e-12:
                    t = (wall - coord) / comp
                    if t > 0 and 0 <= sz + t * d[2] <= wall_h:
                        cands.append(t)
        out[z] = min(cands) if cands else np.inf
    return out


def test_zone_order_and_angles() -> None:
    theta, alpha = zone_angles(45.0)
    assert math.degrees(theta[0]) == pytest.approx(19.6875)  # zone 0: top row ...
    assert math.degrees(alpha[0]) == pytest.approx(-19.6875)  # ... right-most column
    assert math.degrees(theta[63]) == pytest.approx(-19.6875)
    assert math.degrees(alpha[7]) == pytest.approx(19.6875)  # col 7: left
    assert math.degrees(theta[8 * 3]) == pytest.approx(2.8125)
    flipped_t, flipped_a = zone_angles(45.0, flip_lr=True, flip_ud=True)
    assert np.allclose(flipped_a.reshape(8, 8), alpha.reshape(8, 8)[:, ::-1])
    assert np.allclose(flipped_t.reshape(8, 8), theta.reshape(8, 8)[::-1, :])


@pytest.mark.parametrize(("x", "y", "yaw_deg"), [
    (200.0, 150.0, 20.0), (300.0, 177.5, 0.0), (400.0, 250.0, 135.0), (150.0, 100.0, -100.0),
])
def test_ranges_in_the_arena_match_geometry(x: float, y: float, yaw_deg: float) -> None:
    w = World(default_scenario())
    w.set_pose(x, y, math.radians(yaw_deg))
    r = w.tof_reading(noise=False)
    expected = _expected_in_box_room(x, y, math.radians(yaw_deg), 555, 355, 300)
    assert np.allclose(r.true_mm, expected, rtol=0, atol=1e-6)
    limits = range_limits(default_scenario().tof)
    assert np.array_equal(r.valid, np.isfinite(expected) & (expected <= limits))
    dist, valid = w.tof_truth(noise=False)
    assert np.allclose(dist[valid], expected[valid]) and (dist[~valid] == 0).all()


@settings(max_examples=60, deadline=None)
@given(x=st.floats(70, 485), y=st.floats(70, 285), yaw=st.floats(-math.pi, math.pi))
def test_ranges_match_geometry_at_any_pose(x: float, y: float, yaw: float) -> None:
    w = World(default_scenario())
    w.set_pose(x, y, yaw)
    true = w.tof_reading(noise=False).true_mm
    assert np.allclose(true, _expected_in_box_room(x, y, yaw, 555, 355, 300), rtol=0, atol=1e-6)


def test_floor_rows_in_open_space() -> None:
    """Level sensor 50 mm up: rows 4-7 see the floor at about 1019, 341, 206, 148 mm."""
    w = make_world(width=6000.0, height=6000.0, x=3000.0, y=3000.0)
    r = w.tof_reading(noise=False)
    rows = r.dist_mm.reshape(8, 8)
    for row, spec_value in zip(range(4, 8), (1019, 341, 206, 148), strict=True):
        exact = 50 / math.sin((row - 3.5) * STEP)
        assert rows[row] == pytest.approx(np.full(8, exact), abs=1e-6)
        assert exact == pytest.approx(spec_value, abs=0.5)  # dev-vl53l5cx.md §12
    assert not r.valid[:32].any()  # upper rows: the wall is beyond the maximum range
    assert (r.kind.reshape(8, 8)[4:] == FLOOR).all()


def test_box_obstacle_in_front() -> None:
    box = '[[obstacles]]\nkind = "box"\nx_mm = 2420\ny_mm = 2000\nwidth_mm = 40\n' \
          'depth_mm = 1000\nheight_mm = 100'
    w = make_world(box, width=3000.0)  # the wall behind is in range: a depth edge at the top
    r = w.tof_reading(noise=False)
    theta, alpha = zone_angles(45.0)
    face = 2400.0 - 2040.0  # box face minus the sensor's x
    t = face / (np.cos(theta) * np.cos(alpha))
    z_hit = 50 + t * np.sin(theta)
    on_box = (z_hit <= 100) & (theta > -math.atan(50 / face))
    assert on_box.sum() >= 16
    assert np.allclose(r.true_mm[on_box], t[on_box])
    assert (r.kind[on_box] == OBSTACLE).all()
    above = z_hit > 100
    assert above.any() and (r.kind[above] != OBSTACLE).all()  # over the box: the far wall
    assert r.edge[above | on_box].any()  # the box top is a depth edge


def test_box_top_seen_from_above() -> None:
    low = '[[obstacles]]\nkind = "box"\nx_mm = 2200\ny_mm = 2000\nwidth_mm = 200\n' \
          'depth_mm = 400\nheight_mm = 30'
    r = make_world(low).tof_reading(noise=False)
    theta, _ = zone_angles(45.0)
    row6 = r.true_mm.reshape(8, 8)[6]  # looks down at 14 deg: the 30 mm top is 80 mm ahead
    assert row6 == pytest.approx(np.full(8, 20 / math.sin(-theta[48])), abs=1e-6)
    assert (r.kind.reshape(8, 8)[6] == OBSTACLE).all()


def test_cylinder_in_front() -> None:
    w = make_world('[[obstacles]]\nkind = "cylinder"\nx_mm = 2400\ny_mm = 2000\n'
                   'radius_mm = 100\nheight_mm = 200')
    r = w.tof_reading(noise=False)
    for zone in range(64):
        d = _zone_ray(zone, 0.0)
        o = np.array([2040.0, 2000.0])
        m = o - (2400, 2000)
        a, b, c = d[0] ** 2 + d[1] ** 2, 2 * (d[0] * m[0] + d[1] * m[1]), m @ m - 100**2
        disc = b * b - 4 * a * c
        if disc < 0:
            continue
        t = (-b - math.sqrt(disc)) / (2 * a)
        if 0 <= 50 + t * d[2] <= 200:
            assert r.true_mm[zone] == pytest.approx(t, abs=1e-6)
            assert r.kind[zone] == OBSTACLE


def test_noise_matches_the_datasheet_sigma() -> None:
    w = World(default_scenario())
    w.set_pose(100.0, 177.5, 0.0)  # central zones about 415 mm from the far wall
    errors, valid = [], []
    for i in range(300):
        w.advance_to((i + 1) * 66_000_000)
        r = w.tof_reading()
        errors.append(r.dist_mm - r.true_mm)
        valid.append(r.valid)
    e = np.array(errors)[:, 24:40]  # rows 3 and 4 (wall)
    d = w.tof_reading(noise=False).true_mm[24:40]
    assert np.array(valid)[:, 24:40].all()
    assert np.abs(e.mean(axis=0)).max() < 3 * 0.025 * d.max() / math.sqrt(300) * 1.5
    assert e.std(axis=0) == pytest.approx(0.025 * d, rel=0.2)


def test_dropouts_near_the_maximum_range() -> None:
    horizontal = 1881.0 * math.cos(STEP / 2) ** 2  # central row-3 rays end at 1881 of 1900 mm
    w = make_world(width=6000.0, height=6000.0, x=6000.0 - 40.0 - horizontal, y=3000.0)
    central = [27, 28]
    assert w.tof_reading(noise=False).true_mm[central] == pytest.approx([1881.0, 1881.0])
    drops = []
    for i in range(400):
        w.advance_to((i + 1) * 66_000_000)
        drops.append(~w.tof_reading().valid[central])
    rate = np.array(drops).mean()
    assert 0.05 < rate < 0.15  # "drop about 10 % of returns near the limit"


def test_beyond_the_limit_is_invalid_and_corners_reach_less_far() -> None:
    limits = range_limits(default_scenario().tof)
    assert limits[27] == pytest.approx(1900.0) and limits[0] == pytest.approx(1600.0)
    w = make_world(width=6000.0, height=6000.0, x=6000.0 - 40 - 1750.0, y=3000.0)
    r = w.tof_reading(noise=False)
    wall_rows = r.kind.reshape(8, 8) == WALL
    assert r.valid[27] and not r.valid[24]  # inner zone valid; an outer one (limit < 1750) not
    assert wall_rows[3].all()
