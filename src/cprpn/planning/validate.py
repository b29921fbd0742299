"""The independent path validator every test and benchmark trusts.

It shares no code with :mod:`cprpn.search.geometry` on purpose: a bug in the planners' collision
checker must not be able to hide itself. The segment test is exact rather than sampled: a segment
touches a pixel when it meets the pixel's closed square ``[c - 0.5, c + 0.5] x [r - 0.5, r + 0.5]``
(DESIGN §2, supercover; a segment through a pixel corner touches all four pixels there). For each
segment we evaluate the points where it crosses a pixel boundary line ``x = k + 0.5`` or
``y = k + 0.5`` (and where a point lies on a boundary, the pixels on both sides), plus the midpoints
between consecutive crossings, all in vectorised numpy. Points within ``BOUNDARY_EPS`` of a
boundary count as on it; that only absorbs float noise (~1e-13 px at map sizes) and is kept
below the shared checker's 1e-9 px tolerance on purpose, so that the validator never rejects a
path merely because it grazes a corner inside that tolerance band.

Endpoint rule: a planner must return the exact start and goal it was given as its first and last
points (within ``tol``); the same pixel is not enough.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

BOUNDARY_EPS = 1e-10


@dataclass(frozen=True)
class ValidationReport:
    """Outcome of :func:`validate_path`; ``first_bad_segment`` is -1 unless a segment (or its
    vertex) is not collision-free, then it is the index i of segment (path[i], path[i+1])."""

    ok: bool
    reason: str = ""
    first_bad_segment: int = -1

    def __bool__(self) -> bool:
        return self.ok


def touched_cells(p0, p1) -> np.ndarray:
    """(K, 2) unique (row, col) cells whose closed squares the segment p0-p1 meets (may include
    cells outside any map). Exposed for tests that compare with other supercover routines."""
    seg = np.array([[p0[0], p0[1], p1[0], p1[1]]], dtype=float)
    rows, cols, _ = _segment_cells(seg)
    return np.unique(np.stack([rows, cols], axis=1), axis=0)


def segments_free(free: np.ndarray, path: np.ndarray) -> np.ndarray:
    """Bool (N-1,) per segment of ``path``: True when every pixel it touches is inside the map and
    free. A 1-point path has no segments."""
    free = np.asarray(free, dtype=bool)
    p = np.asarray(path, dtype=float).reshape(-1, 2)
    if len(p) < 2:
        return np.ones(0, dtype=bool)
    seg = np.concatenate([p[:-1], p[1:]], axis=1)  # (S, 4) x0 y0 x1 y1
    rows, cols, owner = _segment_cells(seg)
    h, w = free.shape
    inside = (rows >= 0) & (rows < h) & (cols >= 0) & (cols < w)
    ok_pt = np.zeros(rows.shape, dtype=bool)
    ok_pt[inside] = free[rows[inside], cols[inside]]
    return np.bincount(owner[~ok_pt], minlength=len(seg)) == 0


def validate_path(free: np.ndarray, path, start, goal, *, tol: float = 1e-6) -> ValidationReport:
    """Check that ``path`` is a valid plan from ``start`` to ``goal`` on the ``free`` mask.

    Valid means: a finite (N, 2) array with N >= 1 (N == 1 only when start == goal); the first point
    equals ``start`` and the last equals ``goal`` within ``tol`` px; every vertex lies on a free
    pixel of the map; every segment touches only free pixels (see module docstring).
    """
    free = np.asarray(free, dtype=bool)
    if free.ndim != 2:
        return ValidationReport(False, f"free mask must be 2-D, got shape {free.shape}")
    try:
        p = np.asarray(path, dtype=float)
    except (TypeError, ValueError):
        return ValidationReport(False, "path is not a numeric array")
    if p.ndim != 2 or p.shape[1] != 2:
        return ValidationReport(False, f"path must have shape (N, 2), got {p.shape}")
    if len(p) == 0:
        return ValidationReport(False, "path is empty")
    if not np.isfinite(p).all():
        return ValidationReport(False, "path has non-finite coordinates")
    s = np.asarray(start, dtype=float).reshape(2)
    g = np.asarray(goal, dtype=float).reshape(2)
    if np.abs(p[0] - s).max() > tol:
        return ValidationReport(False, f"path starts at ({p[0, 0]:g}, {p[0, 1]:g}), not at start ({s[0]:g}, {s[1]:g})")
    if np.abs(p[-1] - g).max() > tol:
        return ValidationReport(False, f"path ends at ({p[-1, 0]:g}, {p[-1, 1]:g}), not at goal ({g[0]:g}, {g[1]:g})")
    h, w = free.shape
    r = np.floor(p[:, 1] + 0.5).astype(np.int64)
    c = np.floor(p[:, 0] + 0.5).astype(np.int64)
    inside = (r >= 0) & (r < h) & (c >= 0) & (c < w)
    on_free = np.zeros(len(p), dtype=bool)
    on_free[inside] = free[r[inside], c[inside]]
    if not on_free.all():
        k = int(np.flatnonzero(~on_free)[0])
        where = "outside the map" if not inside[k] else "in an obstacle"
        seg = max(k - 1, 0) if len(p) > 1 else -1
        return ValidationReport(False, f"vertex {k} ({p[k, 0]:g}, {p[k, 1]:g}) is {where}", seg)
    if len(p) == 1:
        return ValidationReport(True)
    seg_ok = segments_free(free, p)
    if not seg_ok.all():
        i = int(np.flatnonzero(~seg_ok)[0])
        return ValidationReport(
            False, f"segment {i} ({p[i, 0]:g}, {p[i, 1]:g}) -> ({p[i + 1, 0]:g}, {p[i + 1, 1]:g}) "
                   "touches an obstacle or leaves the map", i)
    return ValidationReport(True)


def assert_valid(free: np.ndarray, path, start, goal, *, tol: float = 1e-6) -> None:
    """Raise AssertionError with the validator's reason when the path is not valid (for tests)."""
    rep = validate_path(free, path, start, goal, tol=tol)
    if not rep.ok:
        raise AssertionError(f"invalid path: {rep.reason}")


def _boundary_crossings(a0: np.ndarray, a1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For each segment, the values h = k + 0.5 with min(a0, a1) <= h <= max(a0, a1) where the
    coordinate changes (a0 != a1); returns (segment index, t in [0, 1]) for each crossing."""
    lo = np.minimum(a0, a1)
    hi = np.maximum(a0, a1)
    k_lo = np.ceil(lo - 0.5)
    k_hi = np.floor(hi - 0.5)
    n = np.where(a0 != a1, np.maximum(k_hi - k_lo + 1, 0), 0).astype(np.int64)
    total = int(n.sum())
    if total == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0)
    owner = np.repeat(np.arange(len(a0)), n)
    first = np.cumsum(n) - n
    k = k_lo[owner] + (np.arange(total) - first[owner])
    t = (k + 0.5 - a0[owner]) / (a1[owner] - a0[owner])
    return owner, np.clip(t, 0.0, 1.0)


def _segment_cells(seg: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Candidate touched cells for (S, 4) segments: (rows, cols, owning segment), with repeats."""
    x0, y0, x1, y1 = seg.T
    s = len(seg)
    ox, tx = _boundary_crossings(x0, x1)
    oy, ty = _boundary_crossings(y0, y1)
    ends = np.arange(s)
    owner = np.concatenate([ends, ends, ox, oy])
    t = np.concatenate([np.zeros(s), np.ones(s), tx, ty])
    order = np.argsort(owner + 0.5 * t, kind="stable")  # by segment, then by t in [0, 1]
    owner, t = owner[order], t[order]
    # midpoints between consecutive evaluation points of the same segment: the cell interiors
    same = owner[1:] == owner[:-1]
    mid_owner = owner[1:][same]
    mid_t = 0.5 * (t[1:][same] + t[:-1][same])
    owner = np.concatenate([owner, mid_owner])
    t = np.concatenate([t, mid_t])
    x = x0[owner] + t * (x1 - x0)[owner]
    y = y0[owner] + t * (y1 - y0)[owner]
    # a point on a boundary line touches the pixels on both sides of it
    c_lo = np.floor(x + 0.5 - BOUNDARY_EPS).astype(np.int64)
    c_hi = np.floor(x + 0.5 + BOUNDARY_EPS).astype(np.int64)
    r_lo = np.floor(y + 0.5 - BOUNDARY_EPS).astype(np.int64)
    r_hi = np.floor(y + 0.5 + BOUNDARY_EPS).astype(np.int64)
    rows = np.concatenate([r_lo, r_lo, r_hi, r_hi])
    cols = np.concatenate([c_lo, c_hi, c_lo, c_hi])
    return rows, cols, np.tile(owner, 4)
