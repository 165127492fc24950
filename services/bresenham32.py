"""OccupancyMap::markRay's Bresenham walk in int32 arithmetic, run exactly but in jumps.

A NaN or far hit point gives a cell near INT32_MAX, so on the chip the walk's loop bound
`dr + dc + 2` and its error term `2 * err` wrap around and the loop runs for up to 2^31
iterations, nearly all of them outside the 64 x 64 grid. Stepping through them one by one in
Python would take hours; this runs the same walk and returns the same iteration count and the
same cell updates, skipping the stretches that cannot touch the grid.

How the jumps stay exact: the error term's next value is an affine function of the current one
on each interval of a small partition (which branch `2 * err` wraps to, the two comparisons, how
the update wraps), so when the last ``p`` steps repeat the previous ``p`` steps' pieces, the next
periods repeat them too until one of the ``p`` error values leaves its interval. A jump takes as
many whole periods as keep every phase inside its interval, keep one axis off the grid (a cell
can only be touched when both coordinates are inside it), stop short of the hit cell and stay
within the loop bound. Row and column move monotonically, so once an axis has passed the grid it
only comes back after 2^32 moves (its wrapped image), which the loop bound never allows; the
jump limits count the distance to that image anyway.

Assumptions about the C (OccupancyMap.cpp:10-47, as svc-lidar-pose.md section 5 describes it):
`abs`, `-`, `+` and `2 *` on int wrap as the Xtensa's 32-bit ALU does (GCC at -O2 does not trap),
and the loop is `for (int i = 0; i < dr + dc + 2; i++)`, so a wrapped, negative bound runs no
iteration at all.
"""

from __future__ import annotations

from collections.abc import Callable

FAST_LIMIT = 1 << 28  # cells within this range cannot overflow: plain Python ints are exact
_PMAX = 6  # longest period of pieces looked for

Piece = tuple[int, bool, bool, int]


class _Word:
    """Two's complement arithmetic of one word size (32 on the chip; smaller in tests)."""

    def __init__(self, bits: int) -> None:
        self.mod = 1 << bits
        self.min, self.max = -(1 << (bits - 1)), (1 << (bits - 1)) - 1

    def w(self, v: int) -> int:
        """``v`` wrapped into the word."""
        return (v - self.min) % self.mod + self.min


class _Pieces:
    """The affine pieces of one walk's error update (``err`` -> its piece and next value)."""

    def __init__(self, dr: int, dc: int, word: _Word) -> None:
        self.dr, self.dc, self.word = dr, dc, word
        self.neg_dc = word.w(-dc)

    def piece(self, err: int) -> Piece:
        """The interval ``err`` lies in: wrap branch of 2*err, the two tests, the update's wrap."""
        w, mod = self.word.w, self.word.mod
        e2 = w(2 * err)
        t1 = e2 > self.neg_dc
        t2 = e2 < self.dr
        raw = err - (self.dc if t1 else 0) + (self.dr if t2 else 0)
        return (2 * err - e2) // mod, t1, t2, (raw - w(raw)) // mod

    def after(self, err: int, piece: Piece) -> int:
        """The next error value on ``piece`` (the C's two wrapping updates in one)."""
        return (err - (self.dc if piece[1] else 0) + (self.dr if piece[2] else 0)
                - piece[3] * self.word.mod)


def _periods_off_axis(pos: int, step: int, size: int, per_period: int, p: int, mod: int) -> int:
    """Whole periods an axis at ``pos`` (unwrapped) stays off [0, size) and its wrapped images."""
    if 0 <= pos < size:
        return 0
    if per_period == 0:
        return mod
    if step > 0:
        gap = (0 if pos < 0 else mod) - pos
    else:
        gap = pos - (size - 1 if pos >= size else size - 1 - mod)
    return max(0, (gap - p - 1) // per_period)


def _periods_before(count: int, target: int, per_period: int, p: int) -> int:
    """Whole periods before a move count reaching ``target`` (-1: it never reaches it)."""
    if count > target or per_period == 0:
        return -1
    return max(0, (target - count - p) // per_period)


def walk32(r: int, c: int, r1: int, c1: int, touch: Callable[[int, int, bool], None],
           nx: int, ny: int, bits: int = 32) -> int:
    """The walk from cell (r, c) to (r1, c1) with int32 wrap; ``touch`` on in-grid cells.

    Returns the number of iterations the chip's loop runs. ``bits`` sets the word size, so a
    test can check the jumps against plain stepping with words small enough to step through.
    """
    word = _Word(bits)
    _w = word.w
    dr, dc = _w(abs(_w(r1 - r))), _w(abs(_w(c1 - c)))
    sr = 1 if r1 > r else -1
    sc = 1 if c1 > c else -1
    n = _w(dr + dc + 2)
    far_r, far_c = abs(r1 - r), abs(c1 - c)  # moves until each axis is at its end (unwrapped)
    pieces = _Pieces(dr, dc, word)
    err = _w(dr - dc)
    moves_r = moves_c = 0  # row and column moves so far; the cell is (r + sr*moves_r, ...)
    hist: list[tuple[Piece, int]] = []
    i = 0
    while i < n:
        rr, cc = r + sr * moves_r, c + sc * moves_c
        end = moves_r == far_r and moves_c == far_c
        rw, cw = _w(rr), _w(cc)
        if 0 <= rw < nx and 0 <= cw < ny:
            touch(rw, cw, end)
        if end:
            return i + 1
        piece = pieces.piece(err)
        hist.append((piece, err))
        err = pieces.after(err, piece)
        moves_r += piece[1]
        moves_c += piece[2]
        i += 1
        jump = _jump(hist, n - i, rr + sr * piece[1], cc + sc * piece[2], sr, sc,
                     moves_r, moves_c, far_r, far_c, nx, ny, pieces)
        if jump is not None:
            periods, p, drift, per_r, per_c = jump
            err += periods * drift
            moves_r += periods * per_r
            moves_c += periods * per_c
            i += periods * p
            hist.clear()
        elif len(hist) > 2 * _PMAX:
            del hist[0]
    return max(n, 0)


def _jump(hist: list[tuple[Piece, int]], left: int, rr: int, cc: int, sr: int, sc: int,
          moves_r: int, moves_c: int, far_r: int, far_c: int, nx: int, ny: int,
          pieces: _Pieces) -> tuple[int, int, int, int, int] | None:
    """(periods, period, err drift, row and column moves per period) of a safe jump, or None."""
    for p in range(1, _PMAX + 1):
        if len(hist) < 2 * p:
            return None
        last, prev = hist[-p:], hist[-2 * p:-p]
        if any(a[0] != b[0] for a, b in zip(last, prev, strict=True)):
            continue
        drift = last[0][1] - prev[0][1]
        if any(a[1] - b[1] != drift for a, b in zip(last, prev, strict=True)):
            continue
        per_r = sum(x[0][1] for x in last)
        per_c = sum(x[0][2] for x in last)
        mod = pieces.word.mod
        off = max(_periods_off_axis(rr, sr, nx, per_r, p, mod),
                  _periods_off_axis(cc, sc, ny, per_c, p, mod))
        limit = min(left // p, off)
        for count, target, per in ((moves_r, far_r, per_r), (moves_c, far_c, per_c)):
            k = _periods_before(count, target, per, p)
            if k >= 0:
                limit = min(limit, k)
        limit = min(limit, _periods_in_pieces(hist, p, drift, pieces))
        return (limit, p, drift, per_r, per_c) if limit > 0 else None
    return None


def _periods_in_pieces(hist: list[tuple[Piece, int]], p: int, drift: int,
                       pieces: _Pieces) -> int:
    """Whole periods every phase of the period stays on its piece (found by galloping)."""
    starts = [(piece, e + drift) for piece, e in hist[-p:]]  # each phase's next error value

    def holds(k: int) -> bool:  # k periods: phase values start..start + (k-1)*drift
        for piece, e in starts:
            v = e + (k - 1) * drift
            if not pieces.word.min <= v <= pieces.word.max or pieces.piece(v) != piece:
                return False
        return True  # pieces are intervals, so both ends on the piece means all between are

    if drift == 0 or not holds(1):
        return 0 if drift else pieces.word.mod
    lo, hi = 1, 2
    while holds(hi):
        lo, hi = hi, hi * 2
        if hi > pieces.word.mod:
            return lo
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (mid, hi) if holds(mid) else (lo, mid)
    return lo
