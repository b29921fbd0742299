"""Path quality numbers the CLI and the benchmarks report: length, ratio, clearance, turns.

Clearance is the Euclidean distance from a point of the path to the nearest obstacle pixel centre
(the convention robot-radius inflation uses, maps.grid.inflate_mask), measured on the mask the
path was planned on; the map border is not an obstacle. The path is sampled every
``CLEARANCE_STEP_PX`` px so that the minimum between vertices is seen.

A turn is a vertex where the heading changes by more than ``turn_threshold_deg`` (default 10°,
so the 45° steps of a grid path count and the tiny bends smoothing leaves do not); zero-length
segments are ignored.

The length ratio needs a reference: :func:`reference_length` gives the exact any-angle optimum
(a visibility graph over the convex obstacle corners inside Theta*'s ellipse, searched per query:
a few ms on a dense 480 px forest) when that ellipse holds at most
``visibility.REFERENCE_MAX_CORNERS`` corners, else Lazy Theta* and says so: Theta* is not the
optimum (on random-32-32-20 it is 15.0 px where the optimum is 14.216), so a ratio against it
must not be called one.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cprpn.search.geometry import polyline_length

CLEARANCE_STEP_PX = 0.25


@dataclass(frozen=True)
class Reference:
    """A reference length for the ratio: ``method`` is "visibility-graph" (exact) or
    "theta-star" (Lazy Theta*, near-optimal); ``length_px`` is inf when no path exists."""

    length_px: float
    method: str
    corners: int

    @property
    def exact(self) -> bool:
        return self.method == "visibility-graph"

    @property
    def found(self) -> bool:
        return math.isfinite(self.length_px)

    @property
    def label(self) -> str:
        """What to call it in a printout."""
        if self.exact:
            return "exact any-angle optimum (visibility graph)"
        return (f"Lazy Theta* (near-optimal any-angle; the exact visibility graph of "
                f"{self.corners} corners is too large)")

    def to_dict(self) -> dict:
        return {"length_px": self.length_px if self.found else None, "method": self.method,
                "exact": self.exact}


def reference_length(free: np.ndarray, start, goal, *, max_corners: int | None = None) -> Reference:
    """The any-angle reference between the start and goal pixels of the ``free`` mask: the exact
    optimum (a visibility graph over the convex corners inside Theta*'s ellipse,
    :func:`cprpn.search.visibility.anyangle_reference`) when that ellipse holds at most
    ``max_corners`` corners (None: REFERENCE_MAX_CORNERS), else Lazy Theta*, labelled so."""
    from cprpn.search.visibility import REFERENCE_MAX_CORNERS, anyangle_reference

    r = anyangle_reference(free, start, goal,
                           max_corners=REFERENCE_MAX_CORNERS if max_corners is None else max_corners)
    return Reference(r.length if r.result.found else math.inf, r.kind, r.corners)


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
    from scipy.ndimage import binary_erosion  # here: scipy (~0.3 s of start-up) only for reports
    from scipy.spatial import cKDTree

    free = np.asarray(free, dtype=bool)
    occ = ~free
    if not occ.any():
        return float("inf")
    p = np.asarray(path, dtype=float).reshape(-1, 2)
    if len(p) == 0:
        return float("nan")
    # the nearest obstacle centre to any free point is always an obstacle pixel with a
    # non-obstacle 4-neighbour, so only the obstacles' boundary pixels are needed
    edge = occ & ~binary_erosion(occ, border_value=1)
    rows, cols = np.nonzero(edge)
    tree = cKDTree(np.stack([cols, rows], axis=1).astype(float))
    dist, _ = tree.query(_sample(p, CLEARANCE_STEP_PX))
    return float(dist.min())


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
    turn = np.abs((np.diff(heading) + np.pi) % (2 * np.pi) - np.pi)
    deg = np.degrees(turn)
    return int((deg > threshold_deg).sum()), float(deg.max())


def _sample(p: np.ndarray, step: float) -> np.ndarray:
    """Points along the polyline at most ``step`` px apart, vertices included."""
    if len(p) < 2:
        return p
    out = [p[:1]]
    for a, b in zip(p[:-1], p[1:]):
        n = max(int(np.ceil(np.hypot(*(b - a)) / step)), 1)
        t = np.arange(1, n + 1)[:, None] / n
        out.append(a + t * (b - a))
    return np.concatenate(out)
