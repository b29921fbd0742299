"""The network-backed planner: encode -> CP-RPN inference -> threshold -> region planner (+ ladder).

This is the paper's full pipeline behind the one Planner interface. The model is loaded once, in
the constructor; ``plan`` then costs one forward pass plus the region planner.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from cprpn.data.encoding import encode_input
from cprpn.errors import ConfigError, InvalidPointError
from cprpn.maps.grid import check_point, point_cell
from cprpn.planning.base import INVALID, PlanResult
from cprpn.planning.region import RegionPlanner
from cprpn.search.astar import reachable

_THRESHOLD_TOL = 1.0 / 128  # bisection resolution of the connecting threshold


class LearnedPlanner:
    """CP-RPN + Voronoi/skeleton planning inside the predicted region.

    ``weights``: a checkpoint path (default: the weights shipped in the package).
    ``threshold``: corridor-probability cut-off for the region; None takes the value tuned on
    validation seeds and stored in the checkpoint (``extra["threshold"]``), else 0.5.
    ``threshold_range``: (lo, hi) turns on the connecting threshold: per problem, the highest cut-off
    in [lo, hi] whose region still joins start and goal (the smallest connected superlevel set of
    the probability map), or lo when none does. None takes ``extra["threshold_range"]`` when the
    checkpoint has one; pass ``threshold`` alone to force a fixed cut-off.
    ``backend``: inference backend for :class:`cprpn.models.export.InferenceSession`.
    Remaining keyword arguments go to the :class:`RegionPlanner` (e.g. ``allow_full_map``).
    """

    name = "cprpn"

    def __init__(self, weights: str | Path | None = None, threshold: float | None = None,
                 backend: str = "auto", threads: int | None = None,
                 threshold_range: tuple[float, float] | None = None, **region_kwargs) -> None:
        from cprpn.models.checkpoint import default_weights_path, load_checkpoint, model_from_checkpoint
        from cprpn.models.export import InferenceSession

        if threads is not None:
            import torch
            torch.set_num_threads(int(threads))
        self.weights = Path(weights) if weights is not None else default_weights_path()
        ckpt = load_checkpoint(self.weights)
        self.model = model_from_checkpoint(ckpt, self.weights)
        self.session = InferenceSession(self.model, backend=backend)
        extra = ckpt.get("extra") or {}
        self.threshold = float(extra.get("threshold", 0.5) if threshold is None else threshold)
        if threshold_range is None and threshold is None:
            threshold_range = extra.get("threshold_range")
        self.threshold_range = _check_range(threshold_range)
        self.region_planner = RegionPlanner(**region_kwargs)

    def propose(self, free: np.ndarray, start, goal) -> np.ndarray:
        """Corridor probability map (H, W) float32 for this start/goal on this free mask."""
        x = encode_input(free, start, goal)
        return self.session.predict_proba(x)

    def plan(self, free: np.ndarray, start, goal, region: np.ndarray | None = None) -> PlanResult:
        """Plan with the network's region; ``region`` is ignored (the network proposes it)."""
        t0 = time.perf_counter()
        try:
            start = check_point(free, start, "start")
            goal = check_point(free, goal, "goal")
        except InvalidPointError as e:
            return PlanResult(INVALID, planner=self.name, timings={"total": time.perf_counter() - t0},
                              info={"error": str(e)})
        prob = self.propose(free, start, goal)
        t1 = time.perf_counter()
        result = self.plan_from_probability(free, start, goal, prob)
        result.timings = {"inference": t1 - t0, **{k: v for k, v in result.timings.items() if k != "total"},
                          "planner": result.timings.get("total", 0.0),
                          "total": time.perf_counter() - t0}
        return result

    def region_from_probability(self, free: np.ndarray, start, goal,
                                prob: np.ndarray) -> tuple[np.ndarray, float]:
        """(region mask, cut-off used): fixed threshold, or the connecting one (see class doc)."""
        if self.threshold_range is None:
            return prob >= self.threshold, self.threshold
        t = connecting_threshold(free, prob, start, goal, *self.threshold_range)
        t = self.threshold_range[0] if t is None else t
        return prob >= t, t

    def plan_from_probability(self, free: np.ndarray, start, goal, prob: np.ndarray) -> PlanResult:
        """Threshold a probability map and run the region planner with its fallback ladder."""
        t0 = time.perf_counter()
        region, t = self.region_from_probability(free, start, goal, prob)
        t_rule = time.perf_counter() - t0
        result = self.region_planner.plan(free, start, goal, region)
        result.timings = {"threshold": t_rule, **result.timings,
                          "total": result.timings.get("total", 0.0) + t_rule}
        result.planner = self.name
        result.info = {**result.info, "threshold": t, "weights": self.weights.name}
        if self.threshold_range is not None:
            result.info["threshold_range"] = list(self.threshold_range)
        return result


def connecting_threshold(free: np.ndarray, prob: np.ndarray, start, goal, lo: float,
                         hi: float) -> float | None:
    """Highest cut-off t in [lo, hi] (to 1/128) with start and goal joined in {prob >= t} ∩ free.

    Why: a fixed threshold is a compromise, too wide where the network is confident and broken
    where it is not. The largest connecting t gives the smallest region that still holds a path;
    bisection is exact because raising t only removes pixels. The start and goal pixels count as
    inside (the region planner hooks them up anyway). None when even ``lo`` does not connect.
    """
    free = np.asarray(free, dtype=bool)
    s, g = point_cell(start), point_cell(goal)
    centres = (float(s[1]), float(s[0])), (float(g[1]), float(g[0]))  # (x, y) of those pixels

    def joins(t: float) -> bool:
        m = (prob >= t) & free
        m[s] = m[g] = True
        return reachable(m, *centres)

    if joins(hi):
        return float(hi)
    if not joins(lo):
        return None
    while hi - lo > _THRESHOLD_TOL:  # invariant: lo joins, hi does not
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if joins(mid) else (lo, mid)
    return float(lo)


def _check_range(r) -> tuple[float, float] | None:
    if r is None:
        return None
    try:
        lo, hi = (float(v) for v in r)
    except (TypeError, ValueError):
        raise ConfigError(f"threshold_range must be two numbers (lo, hi), got {r!r}") from None
    if not 0.0 < lo <= hi < 1.0:
        raise ConfigError(f"threshold_range needs 0 < lo <= hi < 1, got ({lo}, {hi})")
    return lo, hi
