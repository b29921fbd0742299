"""The network-backed planner: encode -> CP-RPN inference -> threshold -> region planner (+ ladder).

This is the paper's full pipeline behind the one Planner interface. The model is loaded once, in
the constructor; ``plan`` then costs one forward pass plus the region planner.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from cprpn.data.encoding import encode_input
from cprpn.maps.grid import check_point
from cprpn.errors import InvalidPointError
from cprpn.planning.base import INVALID, PlanResult
from cprpn.planning.region import RegionPlanner


class LearnedPlanner:
    """CP-RPN + Voronoi/skeleton planning inside the predicted region.

    ``weights``: a checkpoint path (default: the weights shipped in the package).
    ``threshold``: corridor-probability cut-off for the region; None takes the value tuned on
    validation seeds and stored in the checkpoint (``extra["threshold"]``), else 0.5.
    ``backend``: inference backend for :class:`cprpn.models.export.InferenceSession`.
    Remaining keyword arguments go to the :class:`RegionPlanner` (e.g. ``allow_full_map``).
    """

    name = "cprpn"

    def __init__(self, weights: str | Path | None = None, threshold: float | None = None,
                 backend: str = "auto", threads: int | None = None, **region_kwargs) -> None:
        from cprpn.models.checkpoint import default_weights_path, load_checkpoint, model_from_checkpoint
        from cprpn.models.export import InferenceSession

        if threads is not None:
            import torch
            torch.set_num_threads(int(threads))
        self.weights = Path(weights) if weights is not None else default_weights_path()
        ckpt = load_checkpoint(self.weights)
        self.model = model_from_checkpoint(ckpt, self.weights)
        self.session = InferenceSession(self.model, backend=backend)
        tuned = (ckpt.get("extra") or {}).get("threshold", 0.5)
        self.threshold = float(tuned if threshold is None else threshold)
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

    def plan_from_probability(self, free: np.ndarray, start, goal, prob: np.ndarray) -> PlanResult:
        """Threshold a probability map and run the region planner with its fallback ladder."""
        region = prob >= self.threshold
        result = self.region_planner.plan(free, start, goal, region)
        result.planner = self.name
        result.info = {**result.info, "threshold": self.threshold, "weights": self.weights.name}
        return result
