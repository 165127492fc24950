"""markRay's walk with int32 wrap: the jumping walk equals plain stepping, NaN rays end."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from services.bresenham32 import walk32
from services.occupancy_map import NX, NY, OccupancyMap


def stepped(r: int, c: int, r1: int, c1: int, nx: int, ny: int, bits: int):
    """The C loop one iteration at a time, in ``bits``-bit two's complement."""
    lo, mod = -(1 << (bits - 1)), 1 << bits

    def w(v: int) -> int:
        return (v - lo) % mod + lo

    dr, dc = w(abs(w(r1 - r))), w(abs(w(c1 - c)))
    sr = 1 if r1 > r else -1
    sc = 1 if c1 > c else -1
    err = w(dr - dc)
    n = w(dr + dc + 2)
    touched = []
    i = 0
    while i < n:
        end = r == r1 and c == c1
        if 0 <= r < nx and 0 <= c < ny:
            touched.append((r, c, end))
        i += 1
        if end:
            break
        e2 = w(2 * err)
        if e2 > w(-dc):
            err = w(err - dc)
            r = w(r + sr)
        if e2 < dr:
            err = w(err + dr)
            c = w(c + sc)
    return max(i, 0), touched


def jumped(r: int, c: int, r1: int, c1: int, nx: int, ny: int, bits: int):
    touched = []
    n = walk32(r, c, r1, c1, lambda a, b, e: touched.append((a, b, e)), nx, ny, bits)
    return n, touched


def cells(bits: int):
    lo, hi = -(1 << (bits - 1)), (1 << (bits - 1)) - 1
    return st.one_of(st.integers(-3, 12), st.integers(lo, hi), st.sampled_from([lo, lo + 1, hi,
                                                                                 hi - 1]))


@st.composite
def walks(draw):
    bits = draw(st.sampled_from([8, 10, 12, 14]))
    return (draw(cells(bits)), draw(cells(bits)), draw(cells(bits)), draw(cells(bits)), bits)


@settings(max_examples=400, deadline=None)
@given(walks())
def test_jumps_match_plain_stepping(walk):
    r, c, r1, c1, bits = walk
    assert jumped(r, c, r1, c1, 8, 8, bits) == stepped(r, c, r1, c1, 8, 8, bits)


def test_wrapping_walks_are_long_and_jumped():
    # a walk whose loop bound stays positive while 2*err wraps: nearly the whole word, stepped
    # here, with cells of the grid touched at its start only
    args = (5, 5, 2**13 - 1, 2, 8, 8, 14)
    n, touched = stepped(*args)
    assert n > 2**12 and touched and all(cell[1] <= 5 for cell in touched)
    assert jumped(*args) == (n, touched)


def test_nan_hit_ends_and_marks_nothing_past_the_grid():
    m = OccupancyMap()
    robot = (1000.0, 1000.0)
    for hit in [(math.nan, math.nan), (math.nan, 1200.0), (1200.0, math.inf), (-math.inf, 900.0),
                (1e30, -1e30)]:
        iterations = m.mark_ray(*robot, *hit)
        assert 0 <= iterations < 2**31
    assert all(v <= 100 for v in m.cells)


def test_one_nan_axis_runs_billions_of_iterations_on_the_chip():
    m = OccupancyMap()
    r0, c0 = m.cell_of(1000.0, 1000.0)
    iterations = m.mark_ray(1000.0, 1000.0, 1200.0, math.nan)  # col -> INT32_MAX
    # the wrapped bound: dr + dc + 2 with dc = INT32_MAX - c0 is positive when dr < c0 - 1
    assert iterations > 2**30
    assert not m.any_dirty()  # free evidence on empty cells changes nothing


def test_normal_rays_unchanged():
    m = OccupancyMap()
    a, b = m.cell_of(120.0, 130.0), m.cell_of(1400.0, 900.0)
    n = m.mark_ray(120.0, 130.0, 1400.0, 900.0)
    want_n, touched = stepped(*a, *b, NX, NY, 32)
    assert n == want_n == max(abs(b[0] - a[0]), abs(b[1] - a[1])) + 1
    assert m.cells[b[0] * NY + b[1]] == 5
    assert [i for i in range(NX * NY) if m.is_dirty(i)] == [b[0] * NY + b[1]]  # free cells were 0
