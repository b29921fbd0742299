"""The default planner (``auto``): per query, exact A* or CP-RPN's corridor, whichever its
measured cost model says is faster.

Why: the network's forward costs ~25 ms on a 480² map where A* takes ~3 ms, while from ~3840²
the corridor wins; a fixed choice loses on one side. Before either runs, the two costs are
predicted from what this process has measured:

- the corridor: the proposer's own :class:`~cprpn.planning.proposal.ProposalCost` (its model
  times the scale it keeps calibrating from every forward, first on warm forwards at warm-up)
  times 1 + the region planner's share of it (an average of what it took: 0.1-0.4 from 480² to
  7680², where a cost per map pixel was off by 4x);
- A*: seconds per expansion times ``kappa`` x d² expansions (d the start-goal octile distance,
  at most the free pixels), both averaged over the A* runs so far (``kappa`` in log space: it
  spans 100x between maps) and measured first on a seeded forest at warm-up.

A* runs when it is predicted cheaper, capped at the expansions the corridor would cost: a wrong
guess costs at most that much before the corridor plans, so a query costs at most about twice
the faster planner and usually the faster one's own time. A* can prove that no path exists; its
grid path is then shortcut by line of sight, as the region planner's is. ``cprpn`` keeps meaning
the paper's method; this planner only chooses. Point robots only: for car-like robots the
default stays ``cprpn-hybrid``.
"""
from __future__ import annotations

import math
import threading
import time

from cprpn.planning.base import OK, PlannerBase, PlanResult
from cprpn.planning.capabilities import Capabilities
from cprpn.planning.compose import fast_path
from cprpn.planning.exact import AStarPlanner
from cprpn.planning.problem import Problem
from cprpn.planning.stop import StopCondition

EMA = 0.2                 # weight of one observation in the running averages
CALIBRATION_SIDE = 400    # px: the seeded forest both planners are timed on at warm-up
CALIBRATION_RUNS = 4      # warm corridor plans there (the proposer's scale moves 30 % a run)
MIN_TIMED_EXPANSIONS = 2000  # fewer expansions say little about the time per expansion


class ChoiceCost:
    """The two predictions and what calibrates them (shared by a service's threads: a lock)."""

    def __init__(self, s_per_expansion: float = 2e-7, kappa: float = 0.05,
                 region_share: float = 0.3) -> None:
        self.s_per_expansion = s_per_expansion
        self.log_kappa = math.log(kappa)
        self.region_share = region_share
        self._lock = threading.Lock()

    def exact_s(self, d_px: float, free_px: int) -> float:
        return self.s_per_expansion * self.expansions(d_px, free_px)

    def expansions(self, d_px: float, free_px: int) -> float:
        return min(math.exp(self.log_kappa) * max(d_px, 1.0) ** 2, float(free_px))

    def learned_s(self, learned, problem: Problem) -> float:
        """Seconds the corridor planner is expected to take on ``problem`` (no network run)."""
        from cprpn.planning.learned import view_px

        proposer = learned.proposer
        k = proposer.view_factor(problem) or 1.0
        cost = proposer.cost
        return cost.scale * cost.model(problem.free.size, view_px(problem.shape, k)) * (1.0 + self.region_share)

    def observe_exact(self, d_px: float, expanded: int, seconds: float, capped: bool) -> None:
        """One A* run: its expansions per d² (a capped run only ever raises the estimate) and,
        when long enough to say, its seconds per expansion."""
        with self._lock:
            if expanded >= MIN_TIMED_EXPANSIONS:
                self.s_per_expansion += EMA * (seconds / expanded - self.s_per_expansion)
            obs = math.log(max(expanded, 1) / max(d_px, 1.0) ** 2)
            if not capped or obs > self.log_kappa:
                self.log_kappa += EMA * (obs - self.log_kappa)

    def observe_learned(self, proposal_s: float, region_s: float) -> None:
        """One corridor plan: the region planner's time as a share of its proposal's."""
        if proposal_s <= 0:
            return
        with self._lock:
            self.region_share += EMA * (region_s / proposal_s - self.region_share)


def octile_px(a, b) -> float:
    dx, dy = abs(a[0] - b[0]), abs(a[1] - b[1])
    return max(dx, dy) + (math.sqrt(2.0) - 1.0) * min(dx, dy)


class AutoPlanner(PlannerBase):
    """The faster of A* and ``cprpn`` per query (see the module); ``info["auto"]`` says which
    ran, what each was predicted to cost and, when A* hit its cap, what it had spent. Keyword
    arguments build the :class:`~cprpn.planning.learned.LearnedPlanner` (weights, threshold, ...)."""

    name = "auto"
    # the network's options build its cprpn; a cost penalty plans on the whole map, as astar
    capabilities = Capabilities(region_rule=True, cost_aware=True)

    def __init__(self, *, learned=None, **learned_kwargs) -> None:
        if learned is None:
            from cprpn.planning.learned import LearnedPlanner

            learned = LearnedPlanner(**learned_kwargs)
        self.learned = learned
        self.exact = AStarPlanner()
        self.cost = ChoiceCost()

    @property
    def predictor(self):
        """The corridor planner's network (services share it between variants)."""
        return self.learned.predictor

    def warm_up(self, robot=None, role: str | None = None, resolution: float | None = None) -> float:
        """Both planners' warm-ups, then each timed warm on a seeded forest: the first
        predictions (the proposer's cost model sees warm forwards, not the cold first one)."""
        from cprpn.planning.base import _warmup_forest

        t0 = time.perf_counter()
        self._warmed().add((robot, role))
        if robot is not None:  # a car's query is refused (point robots only): nothing to load
            return 0.0
        self.learned.warm_up(robot, role, resolution)
        self.exact.warm_up(robot, role, resolution)
        free, start, goal = _warmup_forest(CALIBRATION_SIDE)
        problem = Problem(free, start, goal, resolution=resolution)
        runs = []
        for _ in range(3):
            t = time.perf_counter()
            r = self.exact.search(problem, None)
            runs.append((time.perf_counter() - t, r))
        seconds, r = min(runs, key=lambda x: x[0])
        if r.status == OK:
            self.cost.observe_exact(octile_px(start, goal), r.info["expanded"], seconds, False)
        for _ in range(CALIBRATION_RUNS):  # each forward moves the proposer's scale (observe)
            self._observe_corridor(self.learned.solve(problem))
        return time.perf_counter() - t0

    def _solve(self, problem: Problem, stop: StopCondition | None) -> PlanResult:
        t0 = time.perf_counter()
        fast = fast_path(problem)
        if fast is not None:
            return PlanResult(OK, fast, planner=self.name, rung=0,
                              info={"fast_path": "start sees goal", "auto": {"chose": "line of sight"}})
        d = octile_px(problem.start, problem.goal)
        free_px = problem.free.size  # the bound on A*'s expansions (counting them would cost O(map))
        learned_s = self.cost.learned_s(self.learned, problem)
        exact_s = self.cost.exact_s(d, free_px)
        choice = {"predicted_ms": {"astar": 1e3 * exact_s, "cprpn": 1e3 * learned_s}}
        spent = {}
        if exact_s <= learned_s:
            cap = max(int(learned_s / self.cost.s_per_expansion), 4096)
            result = self.exact.search(problem, stop, max_expansions=cap)
            took = time.perf_counter() - t0
            capped = bool(result.info.get("capped"))
            self.cost.observe_exact(d, result.info["expanded"], took, capped)
            if not capped:
                return self._exact_result(problem, result, choice)
            spent = {"astar_capped": took}
            choice.update(astar_capped_at=cap)
        result = self.learned.solve(problem, stop)
        proposal_s = self._observe_corridor(result)
        result.timings.update(spent)
        result.planner = self.name
        result.info["auto"] = {"chose": self.learned.name, **choice, "proposal_ms": 1e3 * proposal_s}
        return result

    def _observe_corridor(self, result: PlanResult) -> float:
        """Feed one corridor plan's region-planner share to the model; its proposal's seconds."""
        proposal_s = sum(result.timings.get(k, 0.0) for k in ("inference", "threshold"))
        if result.timings.get("planner") is not None:
            self.cost.observe_learned(proposal_s, result.timings["planner"])
        return proposal_s

    def _exact_result(self, problem: Problem, result: PlanResult, choice: dict) -> PlanResult:
        """A*'s answer, its grid path shortcut by line of sight (the region planner's length)."""
        from cprpn.planning.smooth import shortcut

        if result.status == OK:
            t = time.perf_counter()
            result.path = shortcut(problem.free, result.path)
            result.timings["shortcut"] = time.perf_counter() - t
        result.planner = self.name
        result.info["auto"] = {"chose": self.exact.name, **choice}
        return result


__all__ = ["AutoPlanner", "ChoiceCost"]
