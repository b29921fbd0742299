"""UNet-RRT*, MPT-RRT*, MPT-IRRT* and MPT-RRT*-EE: a learned mask, then OMPL inside it.

One job each, as in MPT's ``eval_model.py``: the network predicts a mask on its view of the
problem (the map resampled to the weights' metres per pixel, longer side capped; the same view
rule as CP-RPN's predictor, :func:`cprpn.planning.predictor.view_factor`), the mask is mapped
back to the map's pixels (nearest neighbour) and intersected with the free map, and
:class:`cprpn.planning.sampling.OMPLPlanner` plans with the mask as a validity constraint.

Faithful to MPT: the mask is never patched to hold the start or goal and never checked for
connectivity, so a mask that misses them is a failure (NOT_FOUND with ``no_path_scope`` "mask")
— except MPT-RRT*-EE, which grows the tree in the mask for 1 s and then, without an exact
solution, on the full map (same tree), so it is complete. Stop conditions are the caller's
(the bench gives every RRT* row the same one).

Each baseline is a :class:`MaskProposer` in the one propose-then-plan composition
(:class:`cprpn.planning.compose.ProposeThenPlan`), which owns the fast path, the deadline (one
clock for the network and OMPL: a time limit covers the whole call) and the timings
(``timings["inference"]``: the network).
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch

from cprpn.baselines.checkpoint import baseline_view, default_baseline_weights, family_module, load_baseline
from cprpn.data.encoding import encode_input
from cprpn.data.rescale import upsample_mask
from cprpn.errors import ConfigError
from cprpn.maps.grid import point_cell
from cprpn.data.rescale import network_shape
from cprpn.planning.compose import ProposerBase, ProposeThenPlan
from cprpn.planning.predictor import DEFAULT_THREADS, view_at, view_factor
from cprpn.planning.problem import Problem
from cprpn.planning.proposal import PROPOSAL_SHARE, Proposal, ProposalCost
from cprpn.planning.sampling import OMPLPlanner
from cprpn.planning.stop import StopCondition, deadline_of, remaining_s

EXPLORE_AFTER_S = 1.0   # MPT-RRT*-EE: seconds in the mask before the full map (MPT --explore)
_BACKENDS = (None, "auto", "eager", "inference_mode")  # the baselines run in eager torch


class MaskProposer(ProposerBase):
    """A baseline network's mask on the map (mask ∩ free), from its own view of the problem.

    ``family``: "unet" or "mpt". ``weights``: a baseline checkpoint (default: the shipped
    ``weights/baselines/<family>.pt``; missing -> WeightsError); or pass ``model`` (a module
    built by the family's ``build_model``, e.g. a tiny one in tests) with optional ``planning``
    (view resolution / cap, default 0.1 m/px, 320 px). With a deadline, no mask is proposed when
    its measured cost does not fit in the time left (the composition then plans without it).
    """

    def __init__(self, weights: str | Path | None = None, model: torch.nn.Module | None = None,
                 threads: int | None = None, *, family: str = "mpt", planning: dict | None = None,
                 max_input_side: int | None = None, backend: str | None = None) -> None:
        if family not in ("unet", "mpt"):
            raise ConfigError(f"masked baselines are 'unet' or 'mpt', got {family!r}")
        if backend not in _BACKENDS:
            raise ConfigError(f"baseline planners run in eager torch; backend {backend!r} is not offered")
        self.family = family
        self.name = family
        self.module = family_module(family)
        if model is None:
            self.weights = Path(weights) if weights is not None else default_baseline_weights(family)
            stored, _, model, meta = load_baseline(self.weights)
            if stored != family:
                raise ConfigError(f"{self.weights} holds {stored!r} weights, not {family!r}")
            planning = {**meta.get("planning", {}), **dict(planning or {})}
        else:
            self.weights = None
        if max_input_side is not None:
            planning = {**dict(planning or {}), "max_input_side": int(max_input_side)}
        self.view_meta = baseline_view(planning)
        self.model = model.eval()
        self.threads = DEFAULT_THREADS if threads is None else threads
        if self.threads:  # 0 keeps torch's setting
            torch.set_num_threads(int(self.threads))
        self.cost = ProposalCost(fixed=0.02, per_view_px=2e-6)  # UNet / MPT at 240²: ~0.1 s; learnt

    def _factor(self, problem: Problem) -> float:
        return view_factor(problem, self.view_meta.resolution_m, self.view_meta.max_input_side)

    def propose(self, problem: Problem, stop: StopCondition | None = None) -> Proposal | None:
        """(H, W) bool mask on the map (mask ∩ free) and what the view was; None when it does
        not fit in the time ``stop`` leaves."""
        k = self._factor(problem)
        h, w = network_shape(problem.shape, k)
        if deadline_of(stop) is not None and \
                self.cost.estimate(problem.free.size, h * w) > PROPOSAL_SHARE * remaining_s(stop):
            return None
        t0 = time.perf_counter()
        view = view_at(problem, k)
        t1 = time.perf_counter()
        x = torch.from_numpy(encode_input(view.free, view.start, view.goal))[None]
        with torch.inference_mode():
            mask_view = self.module.predict_mask(self.model, x)[0]
        t2 = time.perf_counter()
        mask = upsample_mask(mask_view, problem.shape) & problem.free
        t3 = time.perf_counter()
        self.cost.observe(problem.free.size, h * w, t3 - t0)
        start_in, goal_in = (bool(mask[point_cell(p)]) for p in (problem.start, problem.goal))
        info = {"network_input": list(view.free.shape), "network_factor": k,
                "mask_view_px": int(mask_view.sum()), "mask_px": int(mask.sum()),
                "start_in_mask": start_in, "goal_in_mask": goal_in,
                "weights": self.weights.name if self.weights else "(given model)"}
        return Proposal(mask, None, view, None, {"inference": t3 - t0}, info)


def masked_baseline(weights: str | Path | None = None, model: torch.nn.Module | None = None,
                    threads: int | None = None, *, family: str = "mpt", algorithm: str = "rrtstar",
                    explore: bool = False, explore_after_s: float = EXPLORE_AFTER_S,
                    name: str | None = None, planning: dict | None = None,
                    max_input_side: int | None = None, backend: str | None = None, seed: int = 0,
                    goal_tolerance_px: float = 2.0, range_px: float | None = None) -> ProposeThenPlan:
    """UNet-RRT*, MPT-RRT*, MPT-IRRT*, MPT-RRT*-EE: a :class:`MaskProposer` + OMPL restricted to
    its mask, never patched (MPT's rule); ``explore``: MPT-RRT*-EE, the mask for
    ``explore_after_s`` (1 s), then the full map with the same tree."""
    proposer = MaskProposer(weights, model, threads, family=family, planning=planning,
                            max_input_side=max_input_side, backend=backend)
    ompl = OMPLPlanner(algorithm, masked=True, goal_tolerance_px=goal_tolerance_px, range_px=range_px,
                       seed=seed, patch_endpoints=False, explore_after_s=explore_after_s if explore else None)
    return ProposeThenPlan(proposer, ompl, name=name or f"{family}-{algorithm}" + ("-ee" if explore else ""))
