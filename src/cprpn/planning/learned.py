"""The learned planner (the ``cprpn`` planner): CP-RPN proposes a corridor, a planner plans in it.

The paper's full pipeline is one :class:`~cprpn.planning.compose.ProposeThenPlan`: a
:class:`CPRPNProposer` (a :class:`~cprpn.planning.predictor.Predictor` -> corridor probability,
then a region rule from :mod:`cprpn.planning.region_rule`: fixed or connecting threshold,
``prob >= t``) and any planner that takes a corridor (default the skeleton region planner with
its fallback ladder) or a restriction (``cprpn-rrtstar``: OMPL RRT* inside the region).

Deadline-aware: with a time limit, the proposer picks the finest view whose predicted cost (a
per-pixel model of the view build, the forward and the rule, :class:`ProposalCost`, calibrated
by every proposal it makes) fits in PROPOSAL_SHARE of the time left, coarser than usual when the
budget is short (``info["deadline_view"]``); when not even a MIN_VIEW_SIDE view fits it proposes
nothing and the composition plans without the network. A deadline far beyond need changes
nothing: the usual view fits.

A second, finer look: when the region does not hold a path (the planner needed its ladder), the
network looks once more at FINER_LOOK times the resolution, as long as that view stays within the
predictor's bound (``PlanningMeta.max_view_side``) and fits in the time left; its region is used
when a path lies inside it (``info["finer_look"]``: its factor; ``finer_look_used``,
``first_look_rung``; ``timings["first_look"]``). Why: walls thinner than a view pixel vanish from
the view (2-px maze walls at the 0.2 m view), the hint then runs through them and the corridor
with it; at twice the resolution they stand. It costs a second forward only where the first
failed (measured: none of 200 dense and sparse forests, 6 of 20 mazes).
"""
from __future__ import annotations

import time
from pathlib import Path

from cprpn.data.rescale import network_shape, upsample_mask
from cprpn.planning.base import PlannerBase
from cprpn.planning.capabilities import Capabilities
from cprpn.planning.compose import ProposerBase, ProposeThenPlan
from cprpn.planning.compose import fast_path  # noqa: F401 (re-export)
from cprpn.planning.predictor import Predictor
from cprpn.planning.problem import Problem
from cprpn.planning.proposal import PROPOSAL_SHARE, Proposal, ProposalCost
from cprpn.planning.region import RegionPlanner
from cprpn.planning.region_rule import connecting_threshold  # noqa: F401 (re-export)
from cprpn.planning.region_rule import RegionRule, apply_rule, rule_from_options
from cprpn.planning.stop import StopCondition, deadline_of, remaining_s

FINER_LOOK = 2.0        # the second look sees the map at this many times the first view's resolution
MIN_VIEW_SIDE = 64      # px: a coarser view is not worth a forward; plan without the network
_COARSEN = 1.25         # factor by which a deadline view shrinks until it fits


def view_px(shape: tuple[int, int], k: float) -> int:
    """Pixels of the network's padded view of a map of ``shape`` at factor ``k`` (what a
    forward costs is modelled on)."""
    h, w = network_shape(shape, k)
    return (h + (-h % 32)) * (w + (-w % 32))  # the network pads to multiples of 32


class CPRPNProposer(ProposerBase):
    """CP-RPN's region: predictor -> probability on the network's view -> region rule -> mask on
    the map. ``rule`` None: the rule stored with the weights."""

    name = "cprpn"
    # what it gives the planner it is paired with (Capabilities.composed): the network's options
    # (weights, threshold), and a corridor that the cost-weighted search can run inside
    capabilities = Capabilities(region_rule=True, cost_aware=True)

    def __init__(self, predictor: Predictor, rule: RegionRule | None = None) -> None:
        self.predictor = predictor
        self.rule: RegionRule = rule or predictor.meta.region_rule
        self.cost = ProposalCost()

    def propose(self, problem: Problem, stop: StopCondition | None = None, *,
                factor: float | None = None) -> Proposal | None:
        """Probability, region and cut-off for ``problem``; ``factor``: the view's map pixels per
        view pixel (default: the weights' view rule, coarser when ``stop``'s deadline is near).
        None when no view of at least MIN_VIEW_SIDE px fits in the time left."""
        info: dict = {"weights": self.predictor.name}
        if factor is None and deadline_of(stop) is not None:
            k = self.predictor.view_factor(problem)
            fit = self._fitting_factor(problem, k, remaining_s(stop))
            if fit is None:
                return None
            if fit != k:
                info["deadline_view"] = True
                factor = fit
        return self._propose_at(problem, factor, stop, info)

    def view_factor(self, problem: Problem) -> float | None:
        """The weights' view rule (:meth:`Predictor.view_factor`)."""
        return self.predictor.view_factor(problem)

    def second_look(self, problem: Problem, first: Proposal,
                    stop: StopCondition | None = None) -> Proposal | None:
        k = self.finer_factor(problem, first)
        if k is None:
            return None
        if deadline_of(stop) is not None and \
                self.cost.estimate(problem.free.size, view_px(problem.shape, k)) > PROPOSAL_SHARE * remaining_s(stop):
            return None
        return self._propose_at(problem, k, stop, {"weights": self.predictor.name})

    def finer_factor(self, problem: Problem, proposal: Proposal) -> float | None:
        """The factor of the second look (FINER_LOOK x the resolution, never finer than the map),
        or None when there is none: the first view was at the map's pixels, or the finer view
        would exceed the predictor's bound (``PlanningMeta.max_view_side``)."""
        k = max(1.0, proposal.view.factor / FINER_LOOK)
        if k >= proposal.view.factor or max(network_shape(problem.shape, k)) > self.predictor.meta.max_view_side:
            return None
        return k

    def _fitting_factor(self, problem: Problem, k: float, left_s: float) -> float | None:
        """The finest factor >= ``k`` whose estimated cost fits in PROPOSAL_SHARE x ``left_s``."""
        budget = PROPOSAL_SHARE * left_s
        while self.cost.estimate(problem.free.size, view_px(problem.shape, k)) > budget:
            k *= _COARSEN
            if max(network_shape(problem.shape, k)) < MIN_VIEW_SIDE:
                return None
        return k

    def _propose_at(self, problem: Problem, factor: float | None, stop: StopCondition | None,
                    info: dict) -> Proposal:
        deadline = deadline_of(stop)
        t0 = time.perf_counter()
        view = self.predictor.view(problem, factor)
        if deadline is not None:
            deadline.check("the network's view")
        t1 = time.perf_counter()
        x = self.predictor.encode(view)  # the map, start/goal and the hint's distance fields
        t_hint = time.perf_counter()
        prob = self.predictor.run(x)
        t2 = time.perf_counter()
        if deadline is not None:
            deadline.check("the network's forward")
        region, cutoff = apply_rule(self.rule, view.free, prob, view.start, view.goal, view.strict)
        region = upsample_mask(region, problem.shape)
        t4 = time.perf_counter()
        self.cost.observe(problem.free.size, view_px(problem.shape, view.factor), t4 - t0)
        info.update(network_input=list(prob.shape), network_factor=view.factor,
                    region_rule=self.rule.to_dict())
        batch = self.predictor.last_batch()
        if batch is not None:
            info["batch"] = batch
        # "inference" is the proposal's network part; view / hint / forward split it (budget tables)
        timings = {"inference": t2 - t0, "threshold": t4 - t2, "view": t1 - t0,
                   "hint": t_hint - t1, "forward": t2 - t_hint}
        return Proposal(region, prob, view, cutoff, timings, info)


class LearnedPlanner(ProposeThenPlan):
    """CP-RPN + planning inside the predicted region (the ``cprpn`` planner).

    ``weights``/``backend``/``threads``/``max_bytes``/``max_input_side`` build the
    :class:`Predictor` (or pass ``predictor``). The region rule is ``rule``, else the one
    ``threshold`` (fixed cut-off) or ``threshold_range`` (connecting threshold) asks for, else the
    rule stored with the weights. ``planner``: what plans in the region (default a
    :class:`RegionPlanner` built from the remaining keyword arguments, e.g. ``allow_full_map``).
    """

    def __init__(self, weights: str | Path | None = None, threshold: float | None = None,
                 threshold_range: tuple[float, float] | None = None, backend: str = "auto",
                 threads: int | None = None, max_bytes: int | str | None = None,
                 max_input_side: int | None = None, *, predictor: Predictor | None = None,
                 rule: RegionRule | None = None, planner: PlannerBase | None = None,
                 name: str = "cprpn", **region_kwargs) -> None:
        predictor = predictor if predictor is not None else \
            Predictor(weights, backend, threads, max_bytes=max_bytes, max_input_side=max_input_side)
        proposer = CPRPNProposer(predictor, rule or rule_from_options(threshold, threshold_range))
        super().__init__(proposer, planner if planner is not None else RegionPlanner(**region_kwargs), name=name)

    @property
    def predictor(self) -> Predictor:
        return self.proposer.predictor

    @property
    def rule(self) -> RegionRule:
        return self.proposer.rule


# LearnedPlanner's network options: what cprpn_masked / cprpn_hybrid keep from their kwargs
_NETWORK_OPTIONS = ("weights", "threshold", "threshold_range", "backend", "threads", "max_bytes",
                    "max_input_side", "predictor", "rule")


def _network_options(kwargs: dict) -> dict:
    """Take the network options out of ``kwargs`` (the rest go to the planner)."""
    return {k: kwargs.pop(k) for k in _NETWORK_OPTIONS if k in kwargs}


def cprpn_masked(algorithm: str = "rrtstar", name: str = "cprpn-rrtstar", kinematic: bool = False,
                 **kwargs) -> LearnedPlanner:
    """CP-RPN's region as OMPL's restriction (the ``cprpn-rrtstar`` planner; ``kinematic``: in
    Reeds–Shepp / Dubins space, ``cprpn-rs-rrtstar``): the network options of
    :class:`LearnedPlanner`, the rest to :class:`~cprpn.planning.sampling.OMPLPlanner` (or
    :class:`~cprpn.planning.sampling_kinematic.KinematicOMPLPlanner`)."""
    if kinematic:
        from cprpn.planning.sampling_kinematic import KinematicOMPLPlanner as planner_class
    else:
        from cprpn.planning.sampling import OMPLPlanner as planner_class

    net = _network_options(kwargs)
    return LearnedPlanner(**net, planner=planner_class(algorithm, masked=True, **kwargs), name=name)


def cprpn_hybrid(name: str = "cprpn-hybrid", **kwargs) -> LearnedPlanner:
    """CP-RPN's region as Hybrid-A*'s corridor (the ``cprpn-hybrid`` planner, car and dubins
    robots): the network options of :class:`LearnedPlanner`, the rest to
    :class:`~cprpn.planning.hybrid.HybridAStarPlanner` (which grows the corridor by what the
    robot needs and climbs its ladder to the full map when the corridor holds no path)."""
    from cprpn.planning.hybrid import HybridAStarPlanner

    net = _network_options(kwargs)
    return LearnedPlanner(**net, planner=HybridAStarPlanner(**kwargs), name=name)


__all__ = ["CPRPNProposer", "LearnedPlanner", "ProposalCost", "cprpn_hybrid", "cprpn_masked"]
