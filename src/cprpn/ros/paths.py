"""Path geometry the robot-facing answers need (numpy only: the HTTP service uses it without ROS).

Why: planners return taut paths, one point per corner (a 45 m warehouse route can be 5 points
860 cells apart), but Nav2 controllers and GetPlan clients expect poses about one map cell apart,
as Nav2's own planners return them. :func:`densify` adds points on the segments only, so the
dense path is the same curve: same length, same validity, every original point kept.
"""
from __future__ import annotations

import numpy as np

DENSE_STEP_PX = 1.0  # spacing of a dense path: one map cell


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


def headings(xy: np.ndarray) -> np.ndarray:
    """Yaw (rad) of each point of an (N, 2) polyline facing the next point; the last point keeps
    the heading of the segment before it (0 for a single point)."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    if len(xy) < 2:
        return np.zeros(len(xy))
    d = np.diff(xy, axis=0)
    yaw = np.arctan2(d[:, 1], d[:, 0])
    return np.append(yaw, yaw[-1])
