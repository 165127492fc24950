"""OccupancyMap (svc-lidar-pose.md section 5): cells, Bresenham marking, dirty bits, recentre."""

from __future__ import annotations

from services.occupancy_map import CELL_MM, LOG_MAX, NX, NY, OccupancyMap, c_div, c_trunc


def test_constants_and_cell_of_truncate_toward_zero():
    assert (NX, NY, CELL_MM, LOG_MAX) == (64, 64, 50, 100)
    m = OccupancyMap()
    assert (m.ox, m.oy) == (0, 0)
    assert m.cell_of(-49.0, 120.0) == (0, 2)  # up to 50 mm below the origin lands in row 0
    assert m.cell_of(-51.0, 0.0) == (-1, 0)
    assert c_trunc(-1.9) == -1 and c_div(-101, 50) == -2 and c_div(101, -50) == -2


def test_mark_ray_walks_bresenham_decrements_and_hits():
    m = OccupancyMap()
    m.cells[:] = bytes([10]) * (NX * NY)
    m.mark_ray(25.0, 25.0, 175.0, 75.0)  # cell (0,0) to (3,1)
    # dr=3, dc=1, err=2: (0,0) -> (1,0) -> (2,1) -> (3,1)
    path = [(0, 0), (1, 0), (2, 1), (3, 1)]
    for r, c in path[:-1]:
        assert m.cells[r * NY + c] == 8, (r, c)
        assert m.is_dirty(r * NY + c)
    assert m.cells[3 * NY + 1] == 15
    changed = {(r, c) for r, c, _ in m.dirty_cells()}
    assert changed == set(path)
    assert m.cells[0 * NY + 1] == 10 and not m.is_dirty(1)


def test_hits_saturate_free_floors_and_unchanged_cells_stay_clean():
    m = OccupancyMap()
    for _ in range(30):
        m.mark_ray(25.0, 25.0, 25.0, 225.0)  # along a row: (0,0) .. (0,4)
    assert m.cells[4] == LOG_MAX
    assert m.cells[0] == 0 and m.cells[2] == 0
    m.clear_dirty()
    m.mark_ray(25.0, 25.0, 25.0, 225.0)
    assert not m.any_dirty()  # free cells at 0 and the hit at 100 do not change
    m.mark_ray(-5000.0, 25.0, 25.0, 25.0)  # starts far out of bounds, still reaches its end
    assert m.cells[0] == 5


def test_recenter_moves_origin_shifts_whole_cells_and_clears_dirty():
    m = OccupancyMap()
    m.cells[0] = 42
    m.mark_ray(525.0, 525.0, 575.0, 525.0)
    m.recenter(0.0, 0.0)  # the robot at the origin is outside the margins: recentre at once
    assert (m.ox, m.oy) == (-1600, -1600) and m.origin_changed
    assert m.cells[32 * NY + 32] == 42 and m.cells[0] == 0
    assert not m.any_dirty()
    m.origin_changed = False
    m.recenter(10.0, -20.0)  # now well inside [8, 56): nothing happens
    assert (m.ox, m.oy) == (-1600, -1600) and not m.origin_changed
    m.recenter(1270.0, 0.0)  # row 57: recentre to trunc(x) - 1600, not snapped to the grid
    assert (m.ox, m.oy) == (-330, -1600)
    assert m.cells[(32 - 25) * NY + 32] == 42  # shifted by (-330 + 1600) div 50 = 25 rows
    m.clear()
    assert not any(m.cells) and (m.ox, m.oy) == (-330, -1600) and not m.origin_changed
