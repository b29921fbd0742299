"""Path quality numbers the CLI and the benchmarks report: length, ratio, clearance, turns.

Clearance is the Euclidean distance from a point of the path to the nearest obstacle pixel centre
(the convention robot-radius inflation uses, maps.grid.inflate_mask), measured on the mask the
path was planned on; the map border is not an obstacle. The path is sampled every
``CLEARANCE_STEP_PX`` px so that the minimum between vertices is seen.

A turn is a vertex where the heading changes by more than ``turn_threshold_deg`` (default 10°,
so the 45° steps of a grid path count and the tiny bends smoothing leaves do not); zero-length
segments are ignored.

The length ratio needs a reference: :func:`reference_length` gives the exact any-angle optimum
(A* over the convex obstacle corners inside Theta*'s ellipse, each corner's edges found by a
local visibility scan), or, past the search's budget, Lazy Theta* named an upper bound with the
optimum's bracket: Theta* is not the optimum (on random-32-32-20 it is 15.0 px where the optimum
is 14.216; on 1-px mazes a third longer), so a ratio against it must not be called one.
"""
from __future__ import annotations

import threading
import zlib
from collections import OrderedDict

import numpy as np

from cprpn.kinematics.space import wrap_angle
from cprpn.search.geometry import polyline_length

CLEARANCE_STEP_PX = 0.25


def reference_length(free: np.ndarray, start, goal, *, max_corners: int | None = None):
    """The any-angle reference between the start and goal pixels of the ``free`` mask, a
    :class:`cprpn.search.visibility.AnyAngleReference`: the exact optimum (A* over the convex
    obstacle corners inside Theta*'s ellipse) unless the search runs past its budget or the
    ellipse holds more than ``max_corners`` corners (None: REFERENCE_MAX_CORNERS); then Lazy
    Theta*, labelled an upper bound with the optimum's bracket."""
    from cprpn.search.visibility import REFERENCE_MAX_CORNERS, anyangle_reference

    return anyangle_reference(free, start, goal,
                              max_corners=REFERENCE_MAX_CORNERS if max_corners is None else max_corners)


def path_metrics(free: np.ndarray, path, *, reference_length: float | None = None,
                 resolution: float | None = None, turn_threshold_deg: float = 10.0) -> dict:
    """Metrics of an (N, 2) pixel path on the ``free`` mask.

    Keys: ``length_px``, ``length_m`` (None without ``resolution``), ``ratio`` (length over
    ``reference_length``, e.g. the any-angle optimum; None without it), ``min_clearance_px``,
    ``min_clearance_m``, ``turns``, ``max_turn_deg``, ``vertices``.
    """
    p = np.asarray(path, dtype=float).reshape(-1, 2)
    length = polyline_length(p)
    clearance = min_clearance(free, p)
    turns, max_turn = turning(p, turn_threshold_deg)
    ratio = None
    if reference_length is not None and reference_length > 0:
        ratio = length / float(reference_length)
    return {
        "length_px": length,
        "length_m": length * resolution if resolution is not None else None,
        "ratio": ratio,
        "min_clearance_px": clearance,
        "min_clearance_m": clearance * resolution if resolution is not None and np.isfinite(clearance) else None,
        "turns": turns,
        "max_turn_deg": max_turn,
        "vertices": int(len(p)),
    }


def min_clearance(free: np.ndarray, path) -> float:
    """Smallest distance (px) from the finely sampled path to an obstacle pixel centre; inf when
    the map has no obstacles."""
    free = np.asarray(free, dtype=bool)
    p = np.asarray(path, dtype=float).reshape(-1, 2)
    tree = _obstacle_edges(free)
    if tree is None:
        return float("inf")
    if len(p) == 0:
        return float("nan")
    at_vertex, _ = tree.query(p)
    best = float(at_vertex.min())
    # distance is 1-Lipschitz, so no point of segment (a, b) is nearer than (d(a) + d(b) - |ab|) / 2:
    # only the segments that could beat the vertices are sampled
    seg = np.diff(p, axis=0)
    near = (at_vertex[:-1] + at_vertex[1:] - np.hypot(seg[:, 0], seg[:, 1])) / 2 < best + 1e-9
    if near.any():
        dist, _ = tree.query(_sample(p, CLEARANCE_STEP_PX, near))
        best = min(best, float(dist.min()))
    return best


_EDGE_TREES: OrderedDict = OrderedDict()  # (shape, crc32 of the packed mask) -> (packed mask, tree)
_EDGE_TREES_KEPT = 8
_EDGE_TREES_LOCK = threading.Lock()


def _obstacle_edges(free: np.ndarray):
    """A KD-tree of the obstacles' boundary pixel centres (x, y) of ``free`` (None: no obstacle),
    kept for the last few masks and matched by content: building it reads the whole map (30 ms
    at 1 Mpx), a service plans many queries on one map."""
    from scipy.ndimage import binary_erosion  # here: scipy (~0.3 s of start-up) only for reports
    from scipy.spatial import cKDTree

    bits = np.packbits(free, axis=None)
    key = (free.shape, zlib.crc32(bits))
    with _EDGE_TREES_LOCK:
        hit = _EDGE_TREES.get(key)
        if hit is not None and np.array_equal(hit[0], bits):
            _EDGE_TREES.move_to_end(key)
            return hit[1]
    occ = ~free
    tree = None
    if occ.any():
        # the nearest obstacle centre to any free point is always an obstacle pixel with a
        # non-obstacle 4-neighbour, so only the obstacles' boundary pixels are needed
        edge = occ & ~binary_erosion(occ, border_value=1)
        rows, cols = np.nonzero(edge)
        tree = cKDTree(np.stack([cols, rows], axis=1).astype(float))
    with _EDGE_TREES_LOCK:
        _EDGE_TREES[key] = (bits, tree)
        while len(_EDGE_TREES) > _EDGE_TREES_KEPT:
            _EDGE_TREES.popitem(last=False)
    return tree


def turning(path, threshold_deg: float = 10.0) -> tuple[int, float]:
    """(number of turns sharper than ``threshold_deg``, largest turning angle in degrees)."""
    p = np.asarray(path, dtype=float).reshape(-1, 2)
    if len(p) < 3:
        return 0, 0.0
    v = np.diff(p, axis=0)
    v = v[np.hypot(v[:, 0], v[:, 1]) > 1e-12]
    if len(v) < 2:
        return 0, 0.0
    heading = np.arctan2(v[:, 1], v[:, 0])
    turn = np.abs(wrap_angle(np.diff(heading)))
    deg = np.degrees(turn)
    return int((deg > threshold_deg).sum()), float(deg.max())


def _sample(p: np.ndarray, step: float, segments: np.ndarray | None = None) -> np.ndarray:
    """Points along the polyline at most ``step`` px apart, vertices included (with a bool mask
    ``segments``: the points of those segments only, the first vertex left out)."""
    if len(p) < 2:
        return p
    seg = np.diff(p, axis=0)
    n = np.maximum(np.ceil(np.hypot(seg[:, 0], seg[:, 1]) / step).astype(np.int64), 1)
    if segments is not None:
        n = np.where(segments, n, 0)
    which = np.repeat(np.arange(len(seg)), n)  # segment of each sample
    t = (np.arange(len(which)) - np.repeat(np.cumsum(n) - n, n) + 1) / np.repeat(n, n)
    points = p[which] + t[:, None] * seg[which]
    return points if segments is not None else np.concatenate([p[:1], points])
