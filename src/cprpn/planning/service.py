"""Planners kept alive by long-running services (the HTTP server and the ROS node).

Why a module of its own: both services keep planners across requests (the learned planner loads
its network once, in its constructor) and build them the same way. The corridor a planner
searched in is its result's ``proposal`` (:class:`cprpn.planning.proposal.Proposal`).
"""
from __future__ import annotations

import threading

from cprpn.planning.registry import get_planner, planner_names


class PlannerCache:
    """Planners built once per (name, options) and shared by every request.

    Creation is locked, so two first requests do not both load the network; planning itself is
    not serialised (the planners keep no per-query state, and torch inference is re-entrant).
    """

    def __init__(self, batching: tuple | None = None) -> None:
        self._planners: dict[tuple, object] = {}
        self._lock = threading.Lock()
        # (window_s, max_batch[, batcher class]): batch the network's concurrent forwards
        self.batching = batching

    def get(self, name: str, **options):
        """The planner registered as ``name`` built with ``options`` (ConfigError if unknown)."""
        key = (name, tuple(sorted(options.items())))
        with self._lock:
            planner = self._planners.get(key)
            if planner is None:
                planner = get_planner(name, **options)
                predictor = getattr(getattr(planner, "proposer", None), "predictor", None)
                if self.batching is not None and hasattr(predictor, "enable_batching"):
                    predictor.enable_batching(*self.batching)
                self._planners[key] = planner
            return planner

    @staticmethod
    def names() -> list[str]:
        return planner_names()
