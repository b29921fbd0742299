"""Segment geometry on a pixel grid: supercover line of sight, path checks, polyline length.

One rule everywhere (DESIGN §2): pixel (row r, col c) is the closed square
[c - 0.5, c + 0.5] x [r - 0.5, r + 0.5]; a segment *touches* every pixel whose closed square it
meets, and is collision-free when all touched pixels are free and inside the map. A segment
through a pixel corner therefore touches all four pixels there, which makes a diagonal grid move
exactly as strict as the 8-connected no-corner-cutting rule. A tolerance of ``EPS`` px counts
near-touches as touches, so float noise can only make the check stricter.
"""
from __future__ import annotations

import numba as nb
import numpy as np

from cprpn.errors import MapFormatError

EPS = 1e-9  # px; a segment this close to a pixel's closed square touches it
FAR = 1e9   # px; a coordinate beyond this is off any map (and would overflow the integer walk)


@nb.njit(cache=True, inline="always")
def _minor_range(a0: float, b0: float, a1: float, slope: float, k: int) -> tuple[int, int]:
    """Range of minor-axis cells touched inside major-axis strip k (a = major, b = minor).

    The segment runs from (a0, b0) to (a1, b0 + (a1 - a0) * slope) with a0 <= a1 and
    |slope| <= 1. For pixel-centre end points the minor coordinate at a strip edge is a
    multiple of 1 / (2 |da|) >= 1e-3 away from any pixel edge unless it lies on one, and its
    float error is below 1e-11, so the EPS test classifies corner hits exactly.
    """
    bl = b0 + (max(a0, k - 0.5) - a0) * slope
    bh = b0 + (min(a1, k + 0.5) - a0) * slope
    if bl > bh:
        bl, bh = bh, bl
    return int(np.ceil(bl - 0.5 - EPS)), int(np.floor(bh + 0.5 + EPS))


@nb.njit(cache=True)
def los(free: np.ndarray, x0: float, y0: float, x1: float, y1: float) -> bool:
    """Numba line of sight (no input checks): all touched pixels free and in the map.

    Walks strips along the segment's major axis; in each strip the touched minor-axis cells
    form one range, checked in order with an early exit.
    """
    h, w = free.shape
    if abs(x1 - x0) >= abs(y1 - y0):  # strips are columns, minor axis is rows
        if x0 > x1:
            x0, y0, x1, y1 = x1, y1, x0, y0
        slope = (y1 - y0) / (x1 - x0) if x1 > x0 else 0.0
        for c in range(int(np.ceil(x0 - 0.5 - EPS)), int(np.floor(x1 + 0.5 + EPS)) + 1):
            if c < 0 or c >= w:
                return False
            r0, r1 = _minor_range(x0, y0, x1, slope, c)
            if r0 < 0 or r1 >= h:
                return False
            for r in range(r0, r1 + 1):
                if not free[r, c]:
                    return False
    else:  # strips are rows, minor axis is columns
        if y0 > y1:
            x0, y0, x1, y1 = x1, y1, x0, y0
        slope = (x1 - x0) / (y1 - y0)
        for r in range(int(np.ceil(y0 - 0.5 - EPS)), int(np.floor(y1 + 0.5 + EPS)) + 1):
            if r < 0 or r >= h:
                return False
            c0, c1 = _minor_range(y0, x0, y1, slope, r)
            if c0 < 0 or c1 >= w:
                return False
            for c in range(c0, c1 + 1):
                if not free[r, c]:
                    return False
    return True


@nb.njit(cache=True)
def los_centres(free: np.ndarray, c0: int, r0: int, c1: int, r1: int) -> bool:
    """:func:`los` for segments between two pixel centres that lie in the map, in exact integer
    arithmetic (a supercover Bresenham walk): same answer, several times faster. Hot loop of
    Theta*; no input checks."""
    dc = c1 - c0
    dr = r1 - r0
    if abs(dc) >= abs(dr):  # walk columns; the row moves by at most one per column
        sc = 1 if dc >= 0 else -1
        sr = 1 if dr >= 0 else -1
        ac = abs(dc)
        ar = abs(dr)
        # e = 2|dc| * (minor offset at the next column edge - next row edge); starts at the
        # first half column: ar - ac.
        e = ar - ac
        r = r0
        c = c0
        while True:
            if not free[r, c]:
                return False
            if c == c1:
                return True
            if e > 0:    # crosses the row edge inside this column
                if not free[r + sr, c]:
                    return False
                r += sr
                e -= 2 * ac
            elif e == 0:  # passes exactly through the corner: all four pixels there
                if not (free[r + sr, c] and free[r, c + sc]):
                    return False
                r += sr
                e -= 2 * ac
            c += sc
            e += 2 * ar
    else:  # walk rows
        sc = 1 if dc >= 0 else -1
        sr = 1 if dr >= 0 else -1
        ac = abs(dc)
        ar = abs(dr)
        e = ac - ar
        r = r0
        c = c0
        while True:
            if not free[r, c]:
                return False
            if r == r1:
                return True
            if e > 0:
                if not free[r, c + sc]:
                    return False
                c += sc
                e -= 2 * ar
            elif e == 0:
                if not (free[r, c + sc] and free[r + sr, c]):
                    return False
                c += sc
                e -= 2 * ar
            r += sr
            e += 2 * ac


@nb.njit(cache=True)
def _cells(x0: float, y0: float, x1: float, y1: float, out: np.ndarray) -> int:
    """Write (row, col) of every pixel the segment touches into ``out``; return the count.
    Same walk as :func:`los`."""
    n = 0
    if abs(x1 - x0) >= abs(y1 - y0):
        if x0 > x1:
            x0, y0, x1, y1 = x1, y1, x0, y0
        slope = (y1 - y0) / (x1 - x0) if x1 > x0 else 0.0
        for c in range(int(np.ceil(x0 - 0.5 - EPS)), int(np.floor(x1 + 0.5 + EPS)) + 1):
            r0, r1 = _minor_range(x0, y0, x1, slope, c)
            for r in range(r0, r1 + 1):
                out[n, 0] = r
                out[n, 1] = c
                n += 1
    else:
        if y0 > y1:
            x0, y0, x1, y1 = x1, y1, x0, y0
        slope = (x1 - x0) / (y1 - y0)
        for r in range(int(np.ceil(y0 - 0.5 - EPS)), int(np.floor(y1 + 0.5 + EPS)) + 1):
            c0, c1 = _minor_range(y0, x0, y1, slope, r)
            for c in range(c0, c1 + 1):
                out[n, 0] = r
                out[n, 1] = c
                n += 1
    return n


@nb.njit(cache=True)
def _first_blocked(free: np.ndarray, path: np.ndarray) -> int:
    n = path.shape[0]
    if n == 1:
        return 0 if not los(free, path[0, 0], path[0, 1], path[0, 0], path[0, 1]) else -1
    for i in range(n - 1):
        if not los(free, path[i, 0], path[i, 1], path[i + 1, 0], path[i + 1, 1]):
            return i
    return -1


def as_free_mask(free) -> np.ndarray:
    """C-contiguous bool (H, W) view/copy of a free mask, or MapFormatError."""
    a = np.asarray(free)
    if a.ndim != 2 or a.shape[0] < 1 or a.shape[1] < 1:
        raise MapFormatError(f"a free mask must be a non-empty 2-D array, got shape {a.shape}")
    return np.ascontiguousarray(a, dtype=bool)


def _as_path(path) -> np.ndarray:
    p = np.asarray(path, dtype=float)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"a path is an (N, 2) array of (x, y) points, got shape {p.shape}")
    return np.ascontiguousarray(p)


def _xy(p) -> tuple[float, float]:
    a = np.asarray(p, dtype=float).reshape(-1)
    if a.size != 2:
        raise ValueError(f"a point is (x, y), got {p!r}")
    return float(a[0]), float(a[1])


def line_of_sight(free: np.ndarray, p0, p1) -> bool:
    """True iff every pixel the segment p0 -> p1 touches is free and inside the map.

    p0, p1 are (x, y) pixel points; non-finite points have no line of sight.
    Geometry only, no planner: every planner and validator in cprpn shares this one check.
    """
    f = as_free_mask(free)
    x0, y0 = _xy(p0)
    x1, y1 = _xy(p1)
    if not (np.abs([x0, y0, x1, y1]) < FAR).all():  # also catches nan and inf
        return False
    return bool(los(f, x0, y0, x1, y1))


def supercover_cells(p0, p1) -> np.ndarray:
    """(K, 2) int64 (row, col) of every pixel the segment p0 -> p1 touches (may lie off-map).

    Used to rasterise paths into masks; the same pixels line_of_sight checks.
    """
    x0, y0 = _xy(p0)
    x1, y1 = _xy(p1)
    if not (np.abs([x0, y0, x1, y1]) < FAR).all():
        raise ValueError(f"segment end points must be finite and within {FAR:g} px, got {p0!r} -> {p1!r}")
    # Each strip holds at most (minor extent in the strip) + 2 cells; the extents add up.
    cap = 2 * (int(abs(x1 - x0)) + int(abs(y1 - y0))) + 8
    out = np.empty((cap, 2), dtype=np.int64)
    n = _cells(x0, y0, x1, y1, out)
    return out[:n].copy()


def path_cells(path) -> np.ndarray:
    """(K, 2) unique (row, col) of all pixels an (N, 2) polyline touches (rasterisation)."""
    p = _as_path(path)
    if len(p) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    if len(p) == 1:
        return supercover_cells(p[0], p[0])
    cells = np.concatenate([supercover_cells(p[i], p[i + 1]) for i in range(len(p) - 1)])
    return np.unique(cells, axis=0)


def first_blocked_segment(free: np.ndarray, path) -> int:
    """Index i of the first segment path[i] -> path[i+1] that touches a blocked or off-map
    pixel (for a one-point path, 0 if that point is blocked); -1 when the path is clear.

    Raises ValueError for an empty path: it has no segments to judge.
    """
    f = as_free_mask(free)
    p = _as_path(path)
    if len(p) == 0:
        raise ValueError("an empty path has no segments")
    bad = ~(np.abs(p) < FAR).all(axis=1)  # nan, inf or absurdly far: blocked
    if bad.any():
        k = int(np.argmax(bad))
        head = _first_blocked(f, p[:k]) if k >= 1 else -1
        return head if head >= 0 else max(k - 1, 0)
    return int(_first_blocked(f, p))


def path_collision_free(free: np.ndarray, path) -> bool:
    """True iff the (N >= 1, 2) path's vertices sit on free in-map pixels and every segment
    has line of sight. An empty path is not a path: False."""
    p = _as_path(path)
    if len(p) == 0:
        return False
    return first_blocked_segment(free, p) == -1


def polyline_length(path) -> float:
    """Euclidean length of an (N, 2) polyline in pixels (0 for fewer than 2 points)."""
    p = _as_path(path)
    if len(p) < 2:
        return 0.0
    return float(np.sqrt((np.diff(p, axis=0) ** 2).sum(axis=1)).sum())
