"""One-time costs are paid before a solve's clock starts: the first outermost solve of each kind
of query warms the planner up (``info["load_s"]``); nested planners never warm up on the clock."""
from __future__ import annotations

import time

import numpy as np

from cprpn.planning.base import OK, PlannerBase, PlanResult
from cprpn.planning.problem import Problem
from cprpn.planning.stop import time_limit


class SlowFirstCall(PlannerBase):
    """A planner whose first solve in the process costs ``once_s`` (as compiling a kernel does),
    with an optional inner planner it calls inside its own clock."""

    name = "slow-first"
    region_role = "corridor"

    def __init__(self, once_s: float, inner: PlannerBase | None = None) -> None:
        self.once_s, self.inner, self.calls, self.shapes = once_s, inner, 0, []

    def _solve(self, problem, stop):
        self.calls += 1
        self.shapes.append(problem.shape)
        if self.calls == 1:
            time.sleep(self.once_s)
        if self.inner is not None:
            self.inner.solve(problem, stop)
        path = np.array([problem.start, problem.goal], dtype=float)
        return PlanResult(OK, path=path, planner=self.name)


def _problem() -> Problem:
    return Problem(np.ones((40, 40), dtype=bool), (2.0, 2.0), (30.0, 30.0))


def test_first_solve_keeps_its_deadline_and_reports_the_loading():
    planner = SlowFirstCall(0.3)
    result = planner.solve(_problem(), time_limit(0.1))
    assert result.status == OK and result.timings["total"] < 0.1
    assert result.info["load_s"] >= 0.3
    again = planner.solve(_problem(), time_limit(0.1))
    assert "load_s" not in again.info and planner.calls == 5  # three warm-up solves, two real ones


def test_inner_planners_warm_up_with_the_outer_one_not_on_its_clock():
    inner = SlowFirstCall(0.3)
    outer = SlowFirstCall(0.0, inner)
    result = outer.solve(_problem(), time_limit(0.1))
    assert result.status == OK and result.timings["total"] < 0.1
    assert inner.calls == outer.calls  # every inner solve ran inside an outer one


def test_the_warm_up_runs_each_kind_of_query_once():
    planner = SlowFirstCall(0.0)
    planner.solve(_problem())
    n = planner.calls
    planner.solve(_problem().with_region(np.ones((40, 40), dtype=bool), "corridor"))
    assert planner.calls > n + 1  # a problem with a region is a new kind: warmed up again
    n = planner.calls
    planner.solve(_problem())
    assert planner.calls == n + 1


def test_the_warm_up_leaves_the_proposal_cost_model_alone(tiny_ckpt):
    """A cold first forward is no measure of a proposal's cost: after the warm-up the learned
    planner's cost model is what it was, so a 100 ms deadline still gets the network."""
    from cprpn.planning.registry import get_planner

    planner = get_planner("cprpn", weights=tiny_ckpt)
    before = planner.proposer.cost.scale
    planner.warm_up(None, None, 0.05)
    assert planner.proposer.cost.scale == before
