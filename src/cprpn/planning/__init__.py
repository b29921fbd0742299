"""Planning: the one planner contract and every planner behind it.

``Problem`` (validated query) + a stop condition -> ``planner.solve(problem, stop)`` ->
``PlanResult`` with one ``Status``. Names are re-exported here so user code reads
``from cprpn.planning import Problem, time_limit``; the work lives in the submodules.
"""
from cprpn.planning.base import REASON_KEY, Planner, PlannerBase, PlanResult, Status
from cprpn.planning.problem import Problem
from cprpn.planning.stop import (StopCondition, cost_below, first_solution, iterations, never, protocol,
                                 time_limit)

__all__ = ["Problem", "PlanResult", "Planner", "PlannerBase", "REASON_KEY", "Status", "StopCondition",
           "cost_below", "first_solution", "iterations", "never", "protocol", "time_limit"]
