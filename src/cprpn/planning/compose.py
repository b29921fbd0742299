"""Propose, then plan: the one composition behind every learned region planner.

A :class:`RegionProposer` turns a problem into a :class:`~cprpn.planning.proposal.Proposal`
(CP-RPN's predictor + region rule, the UNet and MPT masks); :class:`ProposeThenPlan` hands that
region to any planner in the role the planner reads (a corridor for the region planner, a
restriction for masked OMPL) and owns what every such pairing needs once:

- the fast path: start == goal, or start sees goal (one straight collision-free segment, which
  is optimal), answers at once without the network (``info["fast_path"]``; not for kinematic
  robots, whose headings a segment ignores);
- the deadline: one clock for the proposer and the planner (``PlannerBase.solve`` starts it);
  a proposer that cannot propose in the time left returns None and the problem is planned
  without the network by ``fallback`` with the time that is left (``info["proposal"]``);
- the second look: when the planner needed its ladder (rung > 0), the proposer may look once
  more (e.g. at a finer view) and its region is used when the path then lies inside it;
- timing (``timings``: the proposer's stages, the planner's stages, ``planner``) and the
  corridor returned to callers (``PlanResult.proposal``).
"""
from __future__ import annotations

import time
from typing import Protocol, runtime_checkable

import numpy as np

from cprpn.planning.base import INVALID, OK, PlannerBase, PlanResult
from cprpn.planning.capabilities import NONE, Capabilities
from cprpn.planning.problem import Problem
from cprpn.planning.proposal import Proposal
from cprpn.planning.stop import StopCondition, deadline_of
from cprpn.search.geometry import line_of_sight


@runtime_checkable
class RegionProposer(Protocol):
    """Makes the region a planner works in. ``propose`` returns None when no proposal fits in
    the time ``stop`` leaves (the composition then plans without it)."""

    name: str

    def propose(self, problem: Problem, stop: StopCondition | None = None) -> Proposal | None:
        ...

    def second_look(self, problem: Problem, first: Proposal,
                    stop: StopCondition | None = None) -> Proposal | None:
        ...

    def view_factor(self, problem: Problem) -> float | None:
        ...


class ProposerBase:
    """Defaults for proposers: no second look, no description beyond the name, no view factor,
    no capabilities (``capabilities``: what it gives the planner it is paired with, see
    :meth:`~cprpn.planning.capabilities.Capabilities.composed`)."""

    name: str = ""
    capabilities: Capabilities = NONE

    def view_factor(self, problem: Problem) -> float | None:
        """Map pixels per pixel of the view this proposer looks at ``problem`` through (None:
        it does not say); a kinematic planner draws its picture no finer than needed."""
        return None

    def propose(self, problem: Problem, stop: StopCondition | None = None) -> Proposal | None:
        raise NotImplementedError

    def second_look(self, problem: Problem, first: Proposal,
                    stop: StopCondition | None = None) -> Proposal | None:
        """A second proposal after the planner needed its ladder on the first (None: none)."""
        return None


def fast_path(problem: Problem) -> np.ndarray | None:
    """The straight path when the start sees the goal (start == goal included), else None."""
    s, g = problem.start, problem.goal
    if s == g or line_of_sight(problem.free, s, g):
        return np.array([s, g], dtype=float)
    return None


class ProposeThenPlan(PlannerBase):
    """``proposer`` proposes a region, ``planner`` plans with it (in its ``region_role``).

    ``fallback``: the planner used when no proposal fits in the time left (default: any-angle
    Theta* on the full map, which the region planner's last rung uses too). ``name``: the
    registry name results carry.
    """

    region_role = None  # it makes its own region

    def __init__(self, proposer: RegionProposer, planner: PlannerBase, *, name: str,
                 fallback: PlannerBase | None = None) -> None:
        if planner.region_role is None:
            raise TypeError(f"planner {planner.name!r} takes no region to plan in")
        self.proposer = proposer
        self.planner = planner
        self.name = name
        if fallback is None:
            from cprpn.planning.exact import AnyAnglePlanner
            fallback = AnyAnglePlanner()
        self.fallback = fallback

    def default_stop(self) -> StopCondition | None:
        return self.planner.default_stop()

    def warm_up(self, robot=None, role: str | None = None, resolution: float | None = None) -> float:
        """:meth:`PlannerBase.warm_up`, leaving the proposer's cost model as it was: a cold
        first forward (kernels loading, the runtime's first call) is no measure of what a
        proposal costs, and would make the next deadlines plan without one."""
        cost = getattr(self.proposer, "cost", None)
        scale = getattr(cost, "scale", None)
        seconds = super().warm_up(robot, role, resolution)
        if scale is not None:
            cost.scale = scale
        return seconds

    def warmup_side(self, resolution: float | None) -> int:
        """The smallest doubling of the base side whose view the proposer runs its network on
        (so the warm-up loads the forward and the region stages too), capped."""
        from cprpn.data.rescale import network_shape
        from cprpn.planning.base import WARMUP_MAX_SIDE, WARMUP_MIN_SIDE
        from cprpn.planning.learned import MIN_VIEW_SIDE

        n = WARMUP_MIN_SIDE
        while n < WARMUP_MAX_SIDE:
            k = self.proposer.view_factor(Problem(np.ones((n, n), dtype=bool), (1.0, 1.0), (2.0, 2.0),
                                                  resolution=resolution))
            if k is None or min(network_shape((n, n), k)) >= MIN_VIEW_SIDE:
                break
            n *= 2
        return min(n, WARMUP_MAX_SIDE)

    def propose(self, problem: Problem, stop: StopCondition | None = None) -> Proposal | None:
        """The proposer's region for ``problem`` (no planning), e.g. for figures."""
        return self.proposer.propose(problem, stop)

    @property
    def capabilities(self) -> Capabilities:  # type: ignore[override]
        """Its proposer's and its planner's
        (:meth:`~cprpn.planning.capabilities.Capabilities.composed`): e.g. it plans for the
        problem's robot in (x, y, θ) when its planner does (``cprpn-hybrid``)."""
        return Capabilities.composed(getattr(self.proposer, "capabilities", NONE), self.planner.capabilities)

    def _solve(self, problem: Problem, stop: StopCondition | None) -> PlanResult:
        # a kinematic query has no straight-line shortcut (headings), and its fallback is the
        # planner itself on the full map: a point-robot fallback cannot plan for it
        if self.planner.kinematic and not problem.kinematic:  # before any network work
            return self.failed(INVALID, f"{self.name} plans for a car or dubins robot: give the problem a "
                                        f"robot and start/goal headings", time.perf_counter())
        fast = None if problem.kinematic else fast_path(problem)
        fallback = self.planner if problem.kinematic else self.fallback
        if fast is not None:
            return PlanResult(OK, fast, planner=self.name, rung=0,
                              info={"fast_path": "start sees goal", "proposer": self.proposer.name})
        # a kinematic planner may show the proposer its robot's picture of the map
        view = self.planner.proposal_view(problem, self.proposer.view_factor(problem), stop=stop) \
            if problem.kinematic else problem
        proposal = self.proposer.propose(view, stop)
        if proposal is None:  # no proposal fits in the time left: plan without the network
            if fallback is self.planner and self.planner.region_role == "restriction":
                problem = problem.with_region(np.ones(problem.free.shape, bool), "restriction")  # all of it
            result = fallback.solve(problem, stop)
            result.timings["planner"] = result.timings.pop("total")
            result.planner = self.name
            result.info = {**result.info, "proposal": "skipped: the network's view does not fit "
                           "in the time left", "fallback": fallback.name, "proposer": self.proposer.name}
            return result
        result = self._plan_in(problem, proposal, stop)
        deadline = deadline_of(stop)
        if result.status != OK or result.rung in (0, None) or (deadline is not None and deadline.expired()):
            return result
        second = self.proposer.second_look(view, proposal, stop)
        if second is None:
            return result
        retry = self._plan_in(problem, second, stop)
        look = {"finer_look": second.info.get("network_factor"), "first_look_rung": result.rung}
        if retry.status == OK and retry.rung == 0:
            retry.info.update(look, finer_look_used=True)
            retry.timings["first_look"] = _spent(result)
            return retry
        result.info.update(look, finer_look_used=False)
        result.timings["second_look"] = _spent(retry)  # paid for either way
        return result

    def _plan_in(self, problem: Problem, proposal: Proposal, stop: StopCondition | None) -> PlanResult:
        """Run the planner with ``proposal.region`` in its role; timings and info merged."""
        result = self.planner.solve(problem.with_region(proposal.region, self.planner.region_role), stop)
        inner = result.timings
        result.timings = {**proposal.timings, **{k: v for k, v in inner.items() if k != "total"},
                          "planner": inner.get("total", 0.0)}
        result.planner = self.name
        result.info = {**result.info, **proposal.info, "proposer": self.proposer.name}
        if proposal.cutoff is not None:
            result.info["threshold"] = proposal.cutoff
        result.proposal = proposal
        return result


def _spent(result: PlanResult) -> float:
    """Seconds one look took: its proposal's stages and the planner's total."""
    return sum(result.timings.get(k, 0.0) for k in ("inference", "threshold", "planner"))
