"""Path post-processing: line-of-sight shortcutting, collision-checked corner cutting and
densifying.

:func:`shortcut` and :func:`smooth` keep a valid path valid (every output segment is checked
with the shared line-of-sight test, or is an unchanged input segment) and never make it longer
(triangle inequality), and both keep the exact first and last points. Every vertex they create is rounded to ``QUANTUM_PX`` *before*
it is checked: PlanResult.to_dict writes 4 decimals, so the written path is exactly the checked
one (a taut path touches obstacle corners, where rounding afterwards could clip a corner).
They use :mod:`cprpn.search.geometry`, the one collision checker planners share; the independent
validator is :mod:`cprpn.planning.validate`.

:func:`densify` changes no geometry: planners return taut paths, one point per corner (a 45 m
warehouse route can be 5 points 860 cells apart), but Nav2 controllers and GetPlan clients
expect poses about one map cell apart, as Nav2's own planners return them. It adds points on the
segments only, so the dense path is the same curve: same length, same validity, every original
point kept. The HTTP service and the ROS node both use it.
"""
from __future__ import annotations

import numba as nb
import numpy as np

from cprpn.search.geometry import as_free_mask, first_blocked_segment, los, polyline_length

QUANTUM_PX = 1e-4  # new vertices lie on this grid (np.round(x, 4) leaves them unchanged)
DENSE_STEP_PX = 1.0  # spacing of a dense path: one map cell


@nb.njit(cache=True, inline="always")
def _q(x: float) -> float:
    """Round to 4 decimals the way np.round does (rint(x * 1e4) / 1e4), so it is idempotent."""
    return np.rint(x * 1e4) / 1e4


def simplify(path) -> np.ndarray:
    """Drop repeated points and interior points exactly collinear with their neighbours (on a
    pixel chain the merged segment touches the same pixels), so later passes do less work. The
    first and last points stay."""
    p = np.asarray(path, dtype=float).reshape(-1, 2)
    if len(p) < 3:
        return p.copy()
    keep = np.ones(len(p), dtype=bool)
    keep[1:] = (np.diff(p, axis=0) != 0).any(axis=1)  # drop each repeat of the previous point
    if not keep[-1]:  # the goal repeats its predecessor: keep the goal, drop the predecessor
        keep[-1] = True
        j = int(np.flatnonzero(keep[:-1])[-1])
        keep[j] = j == 0
    p = p[keep]
    if len(p) < 3:
        return p
    d = np.diff(p, axis=0)
    cross = d[:-1, 0] * d[1:, 1] - d[:-1, 1] * d[1:, 0]
    dot = (d[:-1] * d[1:]).sum(axis=1)
    keep = np.ones(len(p), dtype=bool)
    keep[1:-1] = ~((cross == 0) & (dot > 0))
    return p[keep]


@nb.njit(cache=True)
def _greedy(free: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Keep-mask of a forward greedy pass: from each kept vertex, jump to the last vertex of the
    run that stays visible from it."""
    n = p.shape[0]
    keep = np.zeros(n, dtype=np.bool_)
    keep[0] = True
    keep[n - 1] = True
    i = 0
    while i < n - 1:
        j = i + 1
        while j + 1 < n and los(free, p[i, 0], p[i, 1], p[j + 1, 0], p[j + 1, 1]):
            j += 1
        keep[j] = True
        i = j
    return keep


@nb.njit(cache=True)
def _slide(free, ax, ay, vx, vy, bx, by, steps):
    """Largest fraction t (bisection) such that v' = v + t (a - v), rounded, sees both a and b.
    Up to the rounding, v' lies on a -> v, so |a v'| + |v' b| <= |a v| + |v b| (triangle
    inequality); callers compare lengths to be exact about it."""
    lo, hi = 0.0, 1.0
    for _ in range(steps):
        t = 0.5 * (lo + hi)
        cx, cy = _q(vx + t * (ax - vx)), _q(vy + t * (ay - vy))
        if los(free, cx, cy, bx, by) and los(free, ax, ay, cx, cy):
            lo = t
        else:
            hi = t
    return lo


@nb.njit(cache=True)
def _pull(free: np.ndarray, p: np.ndarray, rounds: int) -> np.ndarray:
    """Taut-string pass over the interior vertices v (neighbours a, b).

    Each vertex slides along its incoming segment towards a as far as it still sees b, then
    along its outgoing segment towards b as far as it still sees a, so it ends up against the
    obstacle corner the path wraps around; a vertex whose neighbours see each other drops onto
    the chord (collinear, removed later). Every move keeps the path valid and never lengthens it.
    """
    q = p.copy()
    n = q.shape[0]
    for _ in range(rounds):
        moved = 0.0
        for i in range(1, n - 1):
            ax, ay = q[i - 1, 0], q[i - 1, 1]
            bx, by = q[i + 1, 0], q[i + 1, 1]
            vx, vy = q[i, 0], q[i, 1]
            if los(free, ax, ay, bx, by):  # v is redundant: park it on the chord (dropped later)
                nx, ny = vx, vy
                if los(free, ax, ay, _q(0.5 * (ax + bx)), _q(0.5 * (ay + by))) and \
                        los(free, _q(0.5 * (ax + bx)), _q(0.5 * (ay + by)), bx, by):
                    nx, ny = _q(0.5 * (ax + bx)), _q(0.5 * (ay + by))
            else:
                t = _slide(free, ax, ay, vx, vy, bx, by, 12)
                if t > 0.0:
                    vx, vy = _q(vx + t * (ax - vx)), _q(vy + t * (ay - vy))
                t = _slide(free, bx, by, vx, vy, ax, ay, 12)
                nx, ny = vx, vy
                if t > 0.0:
                    nx, ny = _q(vx + t * (bx - vx)), _q(vy + t * (by - vy))
            moved = max(moved, np.hypot(nx - q[i, 0], ny - q[i, 1]))
            q[i, 0] = nx
            q[i, 1] = ny
        if moved < 1e-3:
            break
    return q


def shortcut(free: np.ndarray, path, *, tighten: bool = True) -> np.ndarray:
    """Greedy line-of-sight shortcutting of a valid path; returns a valid path no longer than the
    input with the same first and last points.

    A forward greedy pass keeps only the vertices where visibility from the last kept vertex ends;
    with ``tighten`` a taut-string pass then pulls the remaining corners towards the obstacles
    they wrap around, and a last greedy pass removes vertices that became redundant.
    """
    f = as_free_mask(free)
    p = simplify(path)
    if len(p) < 3:
        return p
    p = p[_greedy(f, np.ascontiguousarray(p))]
    if tighten and len(p) >= 3:
        q = _pull(f, np.ascontiguousarray(p), 8)
        if polyline_length(q) < polyline_length(p) and first_blocked_segment(f, q) == -1:
            p = q[_greedy(f, np.ascontiguousarray(q))]
    return p


@nb.njit(cache=True)
def _chaikin(free: np.ndarray, p: np.ndarray, ratio: float, keep: np.ndarray):
    """One corner-cutting pass; corners flagged in ``keep`` stay. Returns the points and, for
    each, the index of the input vertex it came from."""
    n = p.shape[0]
    out = np.empty((2 * n, 2))
    owner = np.empty(2 * n, dtype=np.int64)
    out[0] = p[0]
    owner[0] = 0
    m = 1
    for i in range(1, n - 1):
        if keep[i]:
            out[m] = p[i]
            owner[m] = i
            m += 1
            continue
        qx = _q(p[i, 0] + ratio * (p[i - 1, 0] - p[i, 0]))
        qy = _q(p[i, 1] + ratio * (p[i - 1, 1] - p[i, 1]))
        sx = _q(p[i, 0] + ratio * (p[i + 1, 0] - p[i, 0]))
        sy = _q(p[i, 1] + ratio * (p[i + 1, 1] - p[i, 1]))
        if los(free, qx, qy, sx, sy):
            out[m, 0] = qx
            out[m, 1] = qy
            out[m + 1, 0] = sx
            out[m + 1, 1] = sy
            owner[m] = i
            owner[m + 1] = i
            m += 2
        else:  # the cut would clip an obstacle: keep the corner
            out[m] = p[i]
            owner[m] = i
            m += 1
    out[m] = p[n - 1]
    owner[m] = n - 1
    return out[: m + 1].copy(), owner[: m + 1].copy()


def smooth(free: np.ndarray, path, *, iterations: int = 3, ratio: float = 0.25) -> np.ndarray:
    """Chaikin corner cutting that never touches an obstacle.

    Each iteration replaces every interior corner v by two points a ``ratio`` of the way towards
    its neighbours when the chord between them is collision-free, and keeps v otherwise. The
    other new segments are pieces of the old ones up to the 1e-4 px rounding, so the result is
    checked segment by segment and the corners next to a failing segment are kept (a taut path
    grazes obstacle corners, where rounding can matter). An iteration that would lengthen the
    path (possible only by rounding) ends the smoothing.
    """
    if not 0.0 < ratio <= 0.5:
        raise ValueError(f"ratio must be in (0, 0.5], got {ratio}")
    f = as_free_mask(free)
    p = np.asarray(path, dtype=float).reshape(-1, 2)
    p = simplify(p)
    for _ in range(int(iterations)):
        if len(p) < 3:
            break
        p = np.ascontiguousarray(p)
        keep = np.zeros(len(p), dtype=bool)
        while True:
            q, owner = _chaikin(f, p, float(ratio), keep)
            k = first_blocked_segment(f, q)
            if k < 0:
                break
            before = int(keep.sum())
            keep[owner[k]] = keep[owner[k + 1]] = True
            keep[0] = keep[-1] = False
            if int(keep.sum()) == before:  # an input segment itself is blocked: leave it be
                return p
        if polyline_length(q) > polyline_length(p):
            break
        p = q
    return p


def densify(path, step_px: float = DENSE_STEP_PX) -> np.ndarray:
    """(M, 2) points of the polyline ``path`` ((N, 2) x, y) at most ``step_px`` apart.

    Each segment is cut into ceil(length / step_px) equal parts; the original points are kept
    exactly (they are the corners); repeated points are dropped. An empty path stays empty and
    a one-point path stays one point.
    """
    step = float(step_px)
    if not np.isfinite(step) or step <= 0:
        raise ValueError(f"step_px must be a positive number of pixels, got {step_px!r}")
    p = np.asarray(path, dtype=float).reshape(-1, 2)
    if len(p) < 2:
        return p.copy()
    seg = np.diff(p, axis=0)
    lengths = np.hypot(seg[:, 0], seg[:, 1])
    keep = lengths > 0
    if not keep.any():
        return p[:1].copy()
    starts, seg, lengths = p[:-1][keep], seg[keep], lengths[keep]
    parts = np.maximum(1, np.ceil(lengths / step)).astype(int)
    seg_of = np.repeat(np.arange(len(parts)), parts)          # which segment each point is on
    first = np.cumsum(parts) - parts                          # index of each segment's first point
    t = (np.arange(parts.sum()) - first[seg_of]) / parts[seg_of]
    pts = starts[seg_of] + seg[seg_of] * t[:, None]
    return np.vstack([pts, p[-1:]])
