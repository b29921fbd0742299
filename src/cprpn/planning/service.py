"""Planning inside long-running services (the HTTP server and the ROS node).

Why a module of its own: both services keep planners alive across requests (the learned planner
loads its network once, in its constructor), plan one query under a stop condition, and show the
corridor the planner searched in (the region, and for the learned planner the probability map it
was cut from). Doing that in one place keeps the HTTP viewer and the RViz corridor identical.
"""
from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np

from cprpn.planning.base import PlanResult
from cprpn.planning.problem import Problem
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


@dataclass
class Proposal:
    """What a region-proposing planner looked at: None for planners that plan on the full map."""

    region: np.ndarray | None = None       # bool (H, W): the corridor the planner searched in
    probability: np.ndarray | None = None  # float32 (H, W): the network's corridor probability


def plan_with_proposal(planner, problem: Problem,
                       stop: StopCondition | None = None) -> tuple[PlanResult, Proposal]:
    """Solve ``problem`` and return what the planner proposed, running the network once.

    A region-proposing planner (the learned one) solves through ``solve_with_proposal``; its
    trivial queries (start sees goal) and every other planner give an empty Proposal.
    """
    if not hasattr(planner, "solve_with_proposal"):
        return planner.solve(problem, stop), Proposal()
    result, proposal = planner.solve_with_proposal(problem, stop)
    if proposal is None:  # a fast path: no network ran
        return result, Proposal()
    return result, Proposal(np.asarray(proposal.region, dtype=bool),
                            np.asarray(proposal.prob_on_map(), dtype=np.float32))
