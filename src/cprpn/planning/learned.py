"""The learned planner (the ``cprpn`` planner): predictor -> region rule -> region planner.

The paper's full pipeline behind the one planner contract, composed of parts with one job each:

- a :class:`~cprpn.planning.predictor.Predictor` (weights -> corridor probability),
- a region rule (:mod:`cprpn.planning.region_rule`: fixed or connecting threshold, ``prob >= t``),
- any region planner (default the skeleton planner with its fallback ladder).

Trivial queries never pay for the network: start == goal, or start sees goal (one straight,
collision-free segment, which is optimal), return at once (``info["fast_path"]``).

A second, finer look: when the region does not hold a path (the region planner needed its
ladder), the network looks once more at FINER_LOOK times the resolution, as long as that view
stays within the predictor's bound (twice the input cap) and the stop condition has not fired,
and its region is used when a path lies inside it (``info["finer_look"]``: its factor;
``finer_look_used``, ``first_look_rung``; ``timings["first_look"]``). Why: walls thinner than
a view pixel vanish from the view (2-px maze walls at the 0.2 m view), the hint then runs
through them and the corridor with it; at twice the resolution they stand. It costs a second
forward only where the first failed (measured: none of 200 dense and sparse forests, 6 of 20
mazes).
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cprpn.data.rescale import network_shape, upsample_mask, upsample_prob
from cprpn.planning.base import OK, PlannerBase, PlanResult
from cprpn.planning.predictor import NetworkView, Predictor
from cprpn.planning.problem import Problem
from cprpn.planning.region import RegionPlanner
from cprpn.planning.region_rule import connecting_threshold  # noqa: F401 (re-export)
from cprpn.planning.region_rule import RegionRule, apply_rule, rule_from_options
from cprpn.planning.stop import Progress, StopCondition
from cprpn.search.geometry import line_of_sight

FINER_LOOK = 2.0  # the second look sees the map at this many times the first view's resolution


@dataclass
class Proposal:
    """What the network proposed for one problem.

    The rule runs on the network's view (``view``, see cprpn.data.rescale); ``region`` is mapped
    back to the map's pixels. ``prob`` is on the view's grid; :meth:`prob_on_map` resamples it.
    """

    prob: np.ndarray      # (h, w) float32 corridor probability on the network's view
    region: np.ndarray    # (H, W) bool on the map: {prob >= cutoff} upsampled
    cutoff: float         # the cut-off the rule chose
    inference_s: float    # predictor time (view + forward)
    rule_s: float         # region-rule time (+ mapping back)
    view: NetworkView

    def prob_on_map(self) -> np.ndarray:
        """(H, W) float32 probability on the map's pixels (bilinear; for pictures)."""
        return upsample_prob(self.prob, self.view.map_shape)


class LearnedPlanner(PlannerBase):
    """CP-RPN + planning inside the predicted region.

    ``weights``/``backend``/``threads``/``max_bytes``/``max_input_side`` build the
    :class:`Predictor` (or pass ``predictor``).
    The region rule is ``rule``, else the one ``threshold`` (fixed cut-off) or ``threshold_range``
    (connecting threshold) asks for, else the rule stored with the weights. Remaining keyword
    arguments go to the :class:`RegionPlanner` (e.g. ``allow_full_map``), or pass ``region_planner``.
    """

    name = "cprpn"

    def __init__(self, weights: str | Path | None = None, threshold: float | None = None,
                 threshold_range: tuple[float, float] | None = None, backend: str = "auto",
                 threads: int | None = None, max_bytes: int | str | None = None,
                 max_input_side: int | None = None, *, predictor: Predictor | None = None,
                 rule: RegionRule | None = None, region_planner: PlannerBase | None = None,
                 **region_kwargs) -> None:
        self.predictor = predictor if predictor is not None else \
            Predictor(weights, backend, threads, max_bytes=max_bytes, max_input_side=max_input_side)
        asked = rule_from_options(threshold, threshold_range)
        self.rule: RegionRule = rule or asked or self.predictor.meta.region_rule
        self.region_planner = region_planner if region_planner is not None else RegionPlanner(**region_kwargs)

    def propose(self, problem: Problem, factor: float | None = None) -> Proposal:
        """Probability, region and cut-off for ``problem`` (no planning); ``factor``: see
        :meth:`Predictor.view`."""
        t0 = time.perf_counter()
        prob, view = self.predictor.predict(problem, factor)
        t1 = time.perf_counter()
        region, cutoff = apply_rule(self.rule, view.free, prob, view.start, view.goal, view.strict)
        region = upsample_mask(region, problem.shape)
        return Proposal(prob, region, cutoff, t1 - t0, time.perf_counter() - t1, view)

    def solve(self, problem: Problem, stop: StopCondition | None = None) -> PlanResult:
        """Fast path, or propose a region and plan in it (with the region planner's ladder)."""
        return self.solve_with_proposal(problem, stop)[0]

    def solve_with_proposal(self, problem: Problem, stop: StopCondition | None = None
                            ) -> tuple[PlanResult, Proposal | None]:
        """:meth:`solve`, also returning what the network proposed (None on a fast path), for
        callers that show the corridor (services, viewers) without running the network twice."""
        t0 = time.perf_counter()
        fast = fast_path(problem)
        if fast is not None:
            return PlanResult(OK, fast, planner=self.name, rung=0,
                              timings={"total": time.perf_counter() - t0},
                              info={"fast_path": "start sees goal", "weights": self.predictor.name}), None
        proposal = self.propose(problem)
        result = self.plan_in(problem.with_region(proposal.region), proposal, stop, t0)
        finer = self.finer_factor(problem, proposal) if result.status == OK and result.rung != 0 else None
        if finer is None or (stop is not None and stop(Progress(started=t0))):
            return result, proposal
        second = self.propose(problem, finer)
        retry = self.plan_in(problem.with_region(second.region), second, stop, t0)
        look = {"finer_look": second.view.factor, "first_look_rung": result.rung}  # scalars: bench records
        if retry.status == OK and retry.rung == 0:
            retry.info.update(look, finer_look_used=True)
            retry.timings["first_look"] = result.timings["total"]
            return retry, second
        result.timings["total"] = time.perf_counter() - t0  # the second look is paid for either way
        result.info.update(look, finer_look_used=False)
        return result, proposal

    def finer_factor(self, problem: Problem, proposal: Proposal) -> float | None:
        """The factor of the second look (FINER_LOOK x the resolution, never finer than the map),
        or None when there is none: the first view was at the map's pixels, or the finer view
        would exceed the predictor's bound (``PlanningMeta.max_view_side``)."""
        k = max(1.0, proposal.view.factor / FINER_LOOK)
        if k >= proposal.view.factor or max(network_shape(problem.shape, k)) > self.predictor.meta.max_view_side:
            return None
        return k

    def plan_in(self, problem: Problem, proposal: Proposal, stop: StopCondition | None = None,
                t0: float | None = None) -> PlanResult:
        """Run the region planner on ``problem`` (whose region is ``proposal.region``)."""
        t0 = time.perf_counter() - proposal.inference_s - proposal.rule_s if t0 is None else t0
        result = self.region_planner.solve(problem, stop)
        planner_s = result.timings.get("total", 0.0)
        result.timings = {"inference": proposal.inference_s, "threshold": proposal.rule_s,
                          **{k: v for k, v in result.timings.items() if k != "total"},
                          "planner": planner_s, "total": time.perf_counter() - t0}
        result.planner = self.name
        result.info = {**result.info, "threshold": proposal.cutoff, "region_rule": self.rule.to_dict(),
                       "weights": self.predictor.name, "network_input": list(proposal.prob.shape),
                       "network_factor": proposal.view.factor}
        return result


def fast_path(problem: Problem) -> np.ndarray | None:
    """The straight path when the start sees the goal (start == goal included), else None."""
    s, g = problem.start, problem.goal
    if s == g or line_of_sight(problem.free, s, g):
        return np.array([s, g], dtype=float)
    return None
