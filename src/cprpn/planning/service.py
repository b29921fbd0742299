"""Planning inside long-running services (the HTTP server and the ROS node).

Why a module of its own: both services keep planners alive across requests (the learned planner
loads its network once, in its constructor), plan one query under a stop condition, and show the
corridor the planner searched in (the region, and for the learned planner the probability map it
was cut from). Doing that in one place keeps the HTTP viewer and the RViz corridor identical.
"""
from __future__ import annotations

import threading

from cprpn.planning.base import PlanResult
from cprpn.planning.problem import Problem
from cprpn.planning.proposal import Proposal
from cprpn.planning.registry import get_planner, planner_names
from cprpn.planning.stop import StopCondition


class PlannerCache:
    """Planners built once per (name, options) and shared by every request.

    Creation is locked, so two first requests do not both load the network; planning itself is
    not serialised (the planners keep no per-query state, and torch inference is re-entrant).
    """

    def __init__(self) -> None:
        self._planners: dict[tuple, object] = {}
        self._lock = threading.Lock()

    def get(self, name: str, **options):
        """The planner registered as ``name`` built with ``options`` (ConfigError if unknown)."""
        key = (name, tuple(sorted(options.items())))
        with self._lock:
            planner = self._planners.get(key)
            if planner is None:
                planner = get_planner(name, **options)
                self._planners[key] = planner
            return planner

    @staticmethod
    def names() -> list[str]:
        return planner_names()


def plan_with_proposal(planner, problem: Problem,
                       stop: StopCondition | None = None) -> tuple[PlanResult, Proposal]:
    """Solve ``problem``; also return the corridor the planner proposed (``result.proposal``;
    for planners that plan on the full map and for fast paths a Proposal whose ``region`` and
    ``probability`` are None), so services and pictures show the region without running the
    network twice."""
    result = planner.solve(problem, stop)
    return result, result.proposal if result.proposal is not None else Proposal(None)
