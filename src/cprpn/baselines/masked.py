"""UNet-RRT*, MPT-RRT*, MPT-IRRT* and MPT-RRT*-EE: a learned mask, then OMPL inside it.

One job each, as in MPT's ``eval_model.py``: the network predicts a mask on its view of the
problem (the map resampled to the weights' metres per pixel, longer side capped; the same view
rule as CP-RPN's predictor, :func:`cprpn.planning.predictor.view_factor`), the mask is mapped
back to the map's pixels (nearest neighbour) and intersected with the free map, and
:class:`cprpn.planning.sampling.OMPLPlanner` plans with the mask as a validity constraint.

Faithful to MPT: the mask is never patched to hold the start or goal and never checked for
connectivity, so a mask that misses them is a failure (NO_PATH with ``no_path_scope`` "mask")
— except MPT-RRT*-EE, which grows the tree in the mask for 1 s and then, without an exact
solution, on the full map (same tree), so it is complete. Stop conditions are the caller's
(the bench gives every RRT* row the same one). The network time is reported in
``timings["inference"]``; OMPL's own stop condition starts after it, as MPT times only the solve.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch

from cprpn.baselines.checkpoint import (
    DEFAULT_PLANNING,
    default_baseline_weights,
    family_module,
    load_baseline,
)
from cprpn.data.encoding import encode_input
from cprpn.data.rescale import upsample_mask
from cprpn.errors import ConfigError
from cprpn.maps.grid import point_cell
from cprpn.planning.base import OK, PlannerBase, PlanResult
from cprpn.planning.predictor import DEFAULT_THREADS, view_at, view_factor
from cprpn.planning.problem import Problem
from cprpn.planning.sampling import OMPLPlanner
from cprpn.planning.stop import StopCondition

EXPLORE_AFTER_S = 1.0   # MPT-RRT*-EE: seconds in the mask before the full map (MPT --explore)
_BACKENDS = (None, "auto", "eager", "inference_mode")  # the baselines run in eager torch


class MaskedPlanner(PlannerBase):
    """A baseline network's mask + OMPL RRT* / Informed RRT* restricted to it.

    ``family``: "unet" or "mpt". ``weights``: a baseline checkpoint (default: the shipped
    ``weights/baselines/<family>.pt``; missing -> WeightsError); or pass ``model`` (a module
    built by the family's ``build_model``, e.g. a tiny one in tests) with optional
    ``planning`` (view resolution / cap, default 0.1 m/px, 320 px). ``explore``: MPT-RRT*-EE,
    the mask for ``explore_after_s`` (1 s), then the full map with the same tree.
    """

    def __init__(self, weights: str | Path | None = None, model: torch.nn.Module | None = None,
                 threads: int | None = None, *, family: str = "mpt", algorithm: str = "rrtstar",
                 explore: bool = False, explore_after_s: float = EXPLORE_AFTER_S,
                 name: str | None = None,
                 planning: dict | None = None, max_input_side: int | None = None,
                 backend: str | None = None, seed: int = 0, goal_tolerance_px: float = 2.0,
                 range_px: float | None = None) -> None:
        if family not in ("unet", "mpt"):
            raise ConfigError(f"masked baselines are 'unet' or 'mpt', got {family!r}")
        if backend not in _BACKENDS:
            raise ConfigError(f"baseline planners run in eager torch; backend {backend!r} is not offered")
        self.family = family
        self.module = family_module(family)
        if model is None:
            self.weights = Path(weights) if weights is not None else default_baseline_weights(family)
            stored, _, model, meta = load_baseline(self.weights)
            if stored != family:
                raise ConfigError(f"{self.weights} holds {stored!r} weights, not {family!r}")
            planning = {**meta.get("planning", {}), **dict(planning or {})}
        else:
            self.weights = None
        self.planning = {**DEFAULT_PLANNING, **dict(planning or {})}
        if max_input_side is not None:
            self.planning["max_input_side"] = int(max_input_side)
        self.model = model.eval()
        self.threads = DEFAULT_THREADS if threads is None else threads
        if self.threads:  # 0 keeps torch's setting
            torch.set_num_threads(int(self.threads))
        self.ompl = OMPLPlanner(algorithm, masked=True, goal_tolerance_px=goal_tolerance_px,
                                range_px=range_px, seed=seed, patch_endpoints=False,
                                explore_after_s=explore_after_s if explore else None)
        self.name = name or f"{family}-{algorithm}" + ("-ee" if explore else "")

    def default_stop(self) -> StopCondition:
        return self.ompl.default_stop()

    def predict(self, problem: Problem) -> tuple[np.ndarray, dict]:
        """(H, W) bool mask on the map (mask ∩ free) and what the view was."""
        k = view_factor(problem, float(self.planning["resolution_m"]), int(self.planning["max_input_side"]))
        view = view_at(problem, k)
        x = torch.from_numpy(encode_input(view.free, view.start, view.goal))[None]
        with torch.inference_mode():
            mask_view = self.module.predict_mask(self.model, x)[0]
        mask = upsample_mask(mask_view, problem.shape) & problem.free
        return mask, {"network_input": list(view.free.shape), "network_factor": k,
                      "mask_view_px": int(mask_view.sum())}

    def solve(self, problem: Problem, stop: StopCondition | None = None) -> PlanResult:
        """Predict the mask, then run OMPL in it (start == goal returns at once)."""
        t0 = time.perf_counter()
        if problem.start == problem.goal:
            path = np.array([problem.start, problem.goal], dtype=float)
            return PlanResult(OK, path, planner=self.name, timings={"total": time.perf_counter() - t0},
                              info={"trivial": True})
        mask, view_info = self.predict(problem)
        t_inf = time.perf_counter() - t0
        result = self.ompl.solve(problem.with_region(mask), stop)
        planner_s = result.timings.get("total", 0.0)
        result.timings = {"inference": t_inf, **{k: v for k, v in result.timings.items() if k != "total"},
                          "planner": planner_s, "total": time.perf_counter() - t0}
        result.planner = self.name
        start_in, goal_in = (bool(mask[point_cell(p)]) for p in (problem.start, problem.goal))
        result.info = {**result.info, **view_info, "mask_px": int(mask.sum()),
                       "start_in_mask": start_in, "goal_in_mask": goal_in,
                       "weights": self.weights.name if self.weights else "(given model)"}
        return result
