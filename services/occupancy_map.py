"""OccupancyMap: a 64 x 64 grid of 50 mm cells with hit/free evidence, Bresenham ray marking.

svc-lidar-pose.md section 5 (OccupancyMap.cpp; not in the firmware's SRCS list, so the shipped
build never links it). Cells are uint8, index row*64 + col with row from x and col from y;
0 = unknown/free, 1..100 occupied evidence (+5 at a ray's end cell, -2 on every traversed cell,
the robot's own cell included). A 4096-bit dirty bitmap tracks changed cells; `recenter` moves
the origin to (trunc(x) - 1600, trunc(y) - 1600) when the robot's cell leaves [8, 56) on either
axis, shifting the content by whole cells (the origin itself is not snapped to the grid) and
setting `origin_changed`. The origin starts at (0, 0). Cells and the dirty bitmap are plain
memory, touched only by the task that owns the map (net_tx in the `seed` profile).

The arithmetic is the chip's: cells come from float-to-int32 casts (TRUNC.S: a NaN is INT32_MAX,
huge values saturate) and the walk is int32 with wrap-around. A NaN or far hit point therefore
makes the walk billions of iterations long, as on the chip; :mod:`services.bresenham32` runs such
walks exactly without stepping through their out-of-grid stretches, and `mark_ray` returns the
iteration count so the caller can charge its CPU time.
"""

from __future__ import annotations

from services.bresenham32 import FAST_LIMIT, walk32
from services.util.c_float import to_int32

NX = 64
NY = 64
CELL_MM = 50
LOG_MAX = 100
HIT_INC = 5
FREE_DEC = 2
MARGIN = 8
HALF_SPAN_MM = NX * CELL_MM // 2  # 1600


def c_trunc(v: float) -> int:
    """C `(int32_t)` of a float: toward zero, saturating, NaN -> INT32_MAX."""
    return to_int32(v)


def w32(v: int) -> int:
    """An int32 result as the Xtensa's add/sub leaves it (two's complement wrap)."""
    return ((v + 0x80000000) & 0xFFFFFFFF) - 0x80000000


def c_div(a: int, b: int) -> int:
    """C integer division (toward zero)."""
    q = abs(a) // abs(b)
    return q if (a >= 0) == (b > 0) else -q


class OccupancyMap:
    """The 64 x 64 evidence grid and its dirty bitmap (OccupancyMap.h)."""

    def __init__(self) -> None:
        self.cells = bytearray(NX * NY)
        self.dirty = bytearray(NX * NY // 8)
        self.ox = 0
        self.oy = 0
        self.origin_changed = False
        self._shift_buf: bytearray | None = None

    def clear(self) -> None:
        """Zero the cells and dirty bits, drop originChanged; the origin is kept."""
        self.cells[:] = bytes(NX * NY)
        self.dirty[:] = bytes(len(self.dirty))
        self.origin_changed = False

    def cell_of(self, x: float, y: float) -> tuple[int, int]:
        """(row, col) of a world point, truncated toward zero."""
        return c_trunc((x - self.ox) / CELL_MM), c_trunc((y - self.oy) / CELL_MM)

    def _touch(self, r: int, c: int, hit: bool) -> None:
        if not (0 <= r < NX and 0 <= c < NY):
            return
        i = r * NY + c
        v = self.cells[i]
        nv = min(v + HIT_INC, LOG_MAX) if hit else max(v - FREE_DEC, 0)
        if nv != v:
            self.cells[i] = nv
            self.dirty[i >> 3] |= 1 << (i & 7)

    def mark_ray(self, rx: float, ry: float, hx: float, hy: float) -> int:
        """Free evidence along the ray from the robot, hit evidence at its end (Bresenham).

        Returns the number of loop iterations the chip runs (for the caller's CPU charge).
        """
        r, c = self.cell_of(rx, ry)
        r1, c1 = self.cell_of(hx, hy)
        if not (-FAST_LIMIT < r < FAST_LIMIT and -FAST_LIMIT < c < FAST_LIMIT
                and -FAST_LIMIT < r1 < FAST_LIMIT and -FAST_LIMIT < c1 < FAST_LIMIT):
            return walk32(r, c, r1, c1, self._touch, NX, NY)
        dr, dc = abs(r1 - r), abs(c1 - c)
        sr = 1 if r1 > r else -1
        sc = 1 if c1 > c else -1
        err = dr - dc
        for i in range(dr + dc + 2):
            end = r == r1 and c == c1
            self._touch(r, c, end)
            if end:
                return i + 1
            e2 = 2 * err
            if e2 > -dc:
                err -= dc
                r += sr
            if e2 < dr:
                err += dr
                c += sc
        return dr + dc + 2

    def is_dirty(self, idx: int) -> bool:
        """Bit idx of the dirty bitmap."""
        return bool(self.dirty[idx >> 3] & (1 << (idx & 7)))

    def any_dirty(self) -> bool:
        """Any cell changed since the last clearDirty."""
        return any(self.dirty)

    def clear_dirty(self) -> None:
        """Clear the dirty bitmap."""
        self.dirty[:] = bytes(len(self.dirty))

    def dirty_cells(self) -> list[tuple[int, int, int]]:
        """(row, col, value) of every dirty cell, in index order (the delta packet's body)."""
        out = []
        for byte_i, b in enumerate(self.dirty):
            if b:
                for bit in range(8):
                    if b & (1 << bit):
                        i = byte_i * 8 + bit
                        out.append((i // NY, i % NY, self.cells[i]))
        return out

    def recenter(self, x: float, y: float) -> None:
        """Move the origin around (x, y) when the robot's cell is outside the margins."""
        r, c = self.cell_of(x, y)
        if MARGIN <= r < NX - MARGIN and MARGIN <= c < NY - MARGIN:
            return
        nox, noy = c_trunc(x) - HALF_SPAN_MM, c_trunc(y) - HALF_SPAN_MM
        nox, noy = w32(nox), w32(noy)
        d_r = c_div(w32(nox - self.ox), CELL_MM)
        d_c = c_div(w32(noy - self.oy), CELL_MM)
        if self._shift_buf is None:
            self._shift_buf = bytearray(NX * NY)  # the 4 KiB PSRAM buffer of the first call
        buf = self._shift_buf
        old = self.cells
        for rr in range(NX):
            sr = rr + d_r
            for cc in range(NY):
                sc = cc + d_c
                buf[rr * NY + cc] = old[sr * NY + sc] if 0 <= sr < NX and 0 <= sc < NY else 0
        self.cells[:] = buf
        self.ox, self.oy = nox, noy
        self.origin_changed = True
        self.clear_dirty()
