"""What a planner can do, declared once on its class and asked of the registry by name.

Each planner class (and each region proposer) states its :class:`Capabilities` as the class
attribute ``capabilities``; a composition (:class:`~cprpn.planning.compose.ProposeThenPlan`)
has those of its parts (:meth:`Capabilities.composed`). The CLI, the HTTP service, the ROS
nodes and the benches ask :func:`cprpn.planning.registry.capabilities` (one planner, without
building it) or :func:`cprpn.planning.registry.planners_with` (the names with one capability)
instead of keeping lists of names. This module imports nothing heavy.
"""
from __future__ import annotations

from dataclasses import dataclass, fields


@dataclass(frozen=True)
class Capabilities:
    """What a planner can do (each False unless its class declares it).

    - ``kinematic``: plans for a car or dubins robot, poses (x, y, θ) (``PlannerBase.kinematic``);
      else for a point robot.
    - ``region_rule``: built on CP-RPN's weights and region rule: ``weights``, ``threshold`` and
      ``threshold_range`` apply (``cprpn plan --weights/--threshold/--threshold-range``, the
      services' threshold fields) and a built planner has a ``predictor`` to share.
    - ``weighted``: takes ``heuristic_weight`` >= 1 (weighted search, length <= weight x the
      planner's optimum for its own costs; ``cprpn plan --heuristic-weight``).
    - ``cost_aware``: a cost penalty > 0 applies (``cprpn plan --cost-penalty``,
      :func:`cprpn.search.costmap.check_cost_penalty`): the cost-weighted search on the whole
      map or inside the planner's corridor, for a point robot.
    - ``sampling``: its path comes from OMPL (itself, or inside a proposed region): it improves
      a path for as long as its stop condition lets it.
    - ``protocols``: its stop conditions are the sampling protocols (``cprpn plan --protocol``,
      ``--budget``): the OMPL planners themselves.
    """

    kinematic: bool = False
    region_rule: bool = False
    weighted: bool = False
    cost_aware: bool = False
    sampling: bool = False
    protocols: bool = False

    @staticmethod
    def composed(proposer: Capabilities, planner: Capabilities) -> Capabilities:
        """A region proposer's and a planner's capabilities, paired (ProposeThenPlan): the
        planner's robot, heuristic weight and sampling; the proposer's region rule; cost-aware
        when the proposer's corridor is (CP-RPN's: the cost-weighted search runs inside it) and
        the planner plans for a point robot; no sampling protocols (``cprpn plan`` offers those
        to the OMPL planners themselves)."""
        return Capabilities(kinematic=planner.kinematic, region_rule=proposer.region_rule,
                            weighted=planner.weighted,
                            cost_aware=proposer.cost_aware and not planner.kinematic,
                            sampling=planner.sampling)


NONE = Capabilities()
FIELDS = tuple(f.name for f in fields(Capabilities))  # the capabilities a planner may have

__all__ = ["FIELDS", "NONE", "Capabilities"]
