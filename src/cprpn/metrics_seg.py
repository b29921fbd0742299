"""Segmentation and connectivity metrics of a predicted corridor (the paper's primary metrics).

Shared by the trainer's validation and by the benchmark, so both report the same numbers.

A *region* is a bool (H, W) mask (True = inside the predicted corridor); it is always judged
inside free space, because a planner confined to the region can only use ``region & free``.

Connectivity rule. The project's grid convention is 8-connected moves with no corner cutting:
a diagonal move needs both orthogonal neighbours traversable. Under that rule every allowed
diagonal move can be replaced by two orthogonal moves through traversable cells, so two cells are
connected exactly when they are 4-connected. ``connectivity_ok`` therefore asks the project's
one 4-neighbour search (:func:`cprpn.search.connectivity.reachable`) on ``region & free``, which
is the exact rule, not an approximation; plain 8-connectivity would wrongly join corridors that
touch only at a pixel corner.
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from cprpn.errors import CprpnError
from cprpn.maps.grid import point_cell
from cprpn.search.connectivity import reachable


def _mask(a: object, name: str, shape: tuple[int, ...] | None = None) -> np.ndarray:
    arr = np.asarray(a)
    if arr.ndim != 2:
        raise CprpnError(f"{name} must be a 2-D (H, W) mask, got shape {arr.shape}")
    if shape is not None and arr.shape != shape:
        raise CprpnError(f"{name} has shape {arr.shape}, expected {shape}")
    return arr.astype(bool, copy=False)


def iou(pred_mask: np.ndarray, target: np.ndarray, free: np.ndarray | None = None) -> float:
    """Intersection over union of two bool masks (optionally both restricted to ``free``).

    Two empty masks agree perfectly, so their IoU is 1.0 rather than an undefined 0/0.
    """
    p = _mask(pred_mask, "pred_mask")
    t = _mask(target, "target", p.shape)
    if free is not None:
        f = _mask(free, "free", p.shape)
        p, t = p & f, t & f
    union = int(np.count_nonzero(p | t))
    if union == 0:
        return 1.0
    return float(np.count_nonzero(p & t)) / union


def region_size(region: np.ndarray, free: np.ndarray | None = None) -> int:
    """Number of pixels a planner may search: ``region & free`` (the paper's "region (px)")."""
    r = _mask(region, "region")
    if free is not None:
        r = r & _mask(free, "free", r.shape)
    return int(np.count_nonzero(r))


def _cell(point: object, shape: tuple[int, int], name: str) -> tuple[int, int] | None:
    """Pixel (row, col) of an (x, y) point, or None when it lies outside the map."""
    pt = np.asarray(point, dtype=float).reshape(-1)
    if pt.shape != (2,) or not np.all(np.isfinite(pt)):
        raise CprpnError(f"{name} must be a finite (x, y) point, got {point!r}")
    r, c = point_cell((float(pt[0]), float(pt[1])))
    if not (0 <= r < shape[0] and 0 <= c < shape[1]):
        return None
    return r, c


def connectivity_ok(region: np.ndarray, free: np.ndarray, start: object, goal: object) -> bool:
    """True when start and goal lie in one connected component of ``region & free``.

    Uses the exact no-corner-cutting rule (4-connectivity, see the module docstring). A start or
    goal outside the map, in an obstacle or outside the region makes the region fail: a planner
    confined to it could not even begin.
    """
    r = _mask(region, "region")
    f = _mask(free, "free", r.shape)
    traversable = r & f
    s = _cell(start, r.shape, "start")
    g = _cell(goal, r.shape, "goal")
    if s is None or g is None or not traversable[s] or not traversable[g]:
        return False
    return reachable(traversable, (s[1], s[0]), (g[1], g[0]))  # (x, y) of the (row, col) cells


def batch_metrics(
    regions: np.ndarray,
    targets: np.ndarray,
    frees: np.ndarray,
    starts: Sequence[object] | np.ndarray,
    goals: Sequence[object] | np.ndarray,
) -> dict[str, list[float]]:
    """Per-sample IoU (inside free space), connectivity (0/1) and region size for a batch.

    Arrays are (B, H, W) bool masks and (B, 2) points. Returns lists so callers can sum them
    across batches (or ranks) before averaging; see ``mean_metrics``.
    """
    regions = np.asarray(regions)
    targets = np.asarray(targets)
    frees = np.asarray(frees)
    if regions.ndim != 3 or targets.shape != regions.shape or frees.shape != regions.shape:
        raise CprpnError(
            f"batch masks must share one (B, H, W) shape, got {regions.shape}, "
            f"{targets.shape}, {frees.shape}"
        )
    starts = np.asarray(starts, dtype=float)
    goals = np.asarray(goals, dtype=float)
    n = regions.shape[0]
    if starts.shape != (n, 2) or goals.shape != (n, 2):
        raise CprpnError(f"starts/goals must be ({n}, 2), got {starts.shape}, {goals.shape}")
    out: dict[str, list[float]] = {"iou": [], "conn": [], "region_px": []}
    for i in range(n):
        out["iou"].append(iou(regions[i], targets[i], frees[i]))
        out["conn"].append(float(connectivity_ok(regions[i], frees[i], starts[i], goals[i])))
        out["region_px"].append(float(region_size(regions[i], frees[i])))
    return out


def mean_metrics(per_sample: dict[str, list[float]]) -> dict[str, float]:
    """Means of ``batch_metrics`` lists: mean IoU, connectivity accuracy, mean region px."""
    return {k: (float(np.mean(v)) if len(v) else float("nan")) for k, v in per_sample.items()}
