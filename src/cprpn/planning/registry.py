"""Planner names -> planner classes; the CLI, the bench and the Python API look planners up here.

Imports are lazy so that asking for A* does not import torch or OMPL. An entry names a class or
a factory function; the learned planners are all one composition
(:class:`cprpn.planning.compose.ProposeThenPlan`: a region proposer + a planner), built by
``LearnedPlanner`` / ``cprpn_masked`` / ``masked_baseline``.
"""
from __future__ import annotations

import importlib

from cprpn.errors import ConfigError

# name: (module, class, fixed keyword arguments)
PLANNERS: dict[str, tuple[str, str, dict]] = {
    "cprpn": ("cprpn.planning.learned", "LearnedPlanner", {}),
    # the default: per query the faster of astar and cprpn, by a cost model it measures
    "auto": ("cprpn.planning.auto", "AutoPlanner", {}),
    "cprpn-rrtstar": ("cprpn.planning.learned", "cprpn_masked", {"algorithm": "rrtstar", "name": "cprpn-rrtstar"}),
    "region": ("cprpn.planning.region", "RegionPlanner", {}),
    "cprpn-hybrid": ("cprpn.planning.learned", "cprpn_hybrid", {}),
    "astar": ("cprpn.planning.exact", "AStarPlanner", {}),
    "anyangle": ("cprpn.planning.exact", "AnyAnglePlanner", {}),
    "rrtstar": ("cprpn.planning.sampling", "OMPLPlanner", {"algorithm": "rrtstar", "masked": False}),
    "informed-rrtstar": ("cprpn.planning.sampling", "OMPLPlanner", {"algorithm": "informed-rrtstar", "masked": False}),
    "rrtstar-masked": ("cprpn.planning.sampling", "OMPLPlanner", {"algorithm": "rrtstar", "masked": True}),
    "informed-rrtstar-masked": ("cprpn.planning.sampling", "OMPLPlanner", {"algorithm": "informed-rrtstar", "masked": True}),
    # learned baselines (cprpn.baselines): a predicted mask + OMPL, and MPNet
    "unet-rrtstar": ("cprpn.baselines.masked", "masked_baseline",
                     {"family": "unet", "algorithm": "rrtstar", "name": "unet-rrtstar"}),
    "mpt-rrtstar": ("cprpn.baselines.masked", "masked_baseline",
                    {"family": "mpt", "algorithm": "rrtstar", "name": "mpt-rrtstar"}),
    "mpt-irrtstar": ("cprpn.baselines.masked", "masked_baseline",
                     {"family": "mpt", "algorithm": "informed-rrtstar", "name": "mpt-irrtstar"}),
    "mpt-rrtstar-ee": ("cprpn.baselines.masked", "masked_baseline",
                       {"family": "mpt", "algorithm": "rrtstar", "explore": True,
                        "name": "mpt-rrtstar-ee"}),
    "mpnet": ("cprpn.baselines.mpnet_planner", "MPNetPlanner", {"fallback": True}),
    "mpnet-neural": ("cprpn.baselines.mpnet_planner", "MPNetPlanner", {"fallback": False}),
    # kinematic planners (car / dubins robots, poses (x, y, θ)): Hybrid-A*, full map
    "hybrid-astar": ("cprpn.planning.hybrid", "HybridAStarPlanner", {}),
    "rs-rrtstar": ("cprpn.planning.sampling_kinematic", "KinematicOMPLPlanner", {"algorithm": "rrtstar"}),
    "rs-bitstar": ("cprpn.planning.sampling_kinematic", "KinematicOMPLPlanner", {"algorithm": "bitstar"}),
    "rs-rrtstar-masked": ("cprpn.planning.sampling_kinematic", "KinematicOMPLPlanner",
                          {"algorithm": "rrtstar", "masked": True}),
    "cprpn-rs-rrtstar": ("cprpn.planning.learned", "cprpn_masked",
                         {"algorithm": "rrtstar", "name": "cprpn-rs-rrtstar", "kinematic": True}),
}


# planners built on CP-RPN's weights and region rule: --weights / --threshold / --threshold-range
# (and the services' threshold fields) apply to these; the one place that knows
CPRPN_PLANNERS = ("cprpn", "auto", "cprpn-rrtstar", "cprpn-hybrid", "cprpn-rs-rrtstar")


# planners for car / dubins robots in (x, y, θ) (PlannerBase.kinematic); the others plan for a point
KINEMATIC_PLANNERS = ("hybrid-astar", "cprpn-hybrid", "rs-rrtstar", "rs-bitstar", "rs-rrtstar-masked",
                      "cprpn-rs-rrtstar")


# planners with a heuristic weight (``heuristic_weight`` >= 1: weighted A*, length <= weight x
# optimum for its own costs); the one place that knows (``cprpn plan --heuristic-weight``)
WEIGHTED_PLANNERS = ("astar", "hybrid-astar", "cprpn-hybrid")


def is_kinematic(name: str) -> bool:
    """Whether planner ``name`` plans for a car or dubins robot (poses), without building it."""
    return name in KINEMATIC_PLANNERS


def takes_region_rule(name: str) -> bool:
    """Whether planner ``name`` is built with CP-RPN weights and a region rule (threshold)."""
    return name in CPRPN_PLANNERS


def planner_names() -> list[str]:
    return list(PLANNERS)


def get_planner(name: str, **kwargs):
    """Instantiate the planner registered as ``name``; extra kwargs go to its constructor (or
    factory)."""
    if name not in PLANNERS:
        raise ConfigError(f"unknown planner {name!r}; choose one of: {', '.join(PLANNERS)}")
    module, cls, fixed = PLANNERS[name]
    klass = getattr(importlib.import_module(module), cls)
    return klass(**{**fixed, **kwargs})
