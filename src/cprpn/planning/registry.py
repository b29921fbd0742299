"""Planner names -> planner classes; the CLI, the bench and the Python API look planners up here.

Imports are lazy so that asking for A* does not import torch or OMPL. An entry names a class or
a factory function; the learned planners are all one composition
(:class:`cprpn.planning.compose.ProposeThenPlan`: a region proposer + a planner), built by
``LearnedPlanner`` / ``cprpn_masked`` / ``masked_baseline``.

What a planner can do (:class:`~cprpn.planning.capabilities.Capabilities`: a car or point robot,
CP-RPN's options, a heuristic weight, a cost penalty, OMPL) is declared once, on its class (a
composition: on its proposer's and its planner's classes); :func:`capabilities` answers for one
name, importing that planner's modules only and building nothing, and :func:`planners_with`
lists the names with one capability (importing every planner's module).
"""
from __future__ import annotations

import functools
import importlib

from cprpn.errors import ConfigError
from cprpn.planning.capabilities import FIELDS, Capabilities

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


# The compositions (compose.ProposeThenPlan) an entry's class or factory builds: the proposer's
# module and class, and the entry whose planner plans in the proposed region. Their capabilities
# are those two's (Capabilities.composed), so the registry answers without building the network;
# tests/planning/test_capabilities.py checks that every built planner has exactly these parts.
COMPOSED: dict[str, tuple[str, str, str]] = {
    "cprpn": ("cprpn.planning.learned", "CPRPNProposer", "region"),
    "cprpn-rrtstar": ("cprpn.planning.learned", "CPRPNProposer", "rrtstar-masked"),
    "cprpn-hybrid": ("cprpn.planning.learned", "CPRPNProposer", "hybrid-astar"),
    "unet-rrtstar": ("cprpn.baselines.masked", "MaskProposer", "rrtstar-masked"),
    "mpt-rrtstar": ("cprpn.baselines.masked", "MaskProposer", "rrtstar-masked"),
    "mpt-irrtstar": ("cprpn.baselines.masked", "MaskProposer", "informed-rrtstar-masked"),
    "mpt-rrtstar-ee": ("cprpn.baselines.masked", "MaskProposer", "rrtstar-masked"),
    "cprpn-rs-rrtstar": ("cprpn.planning.learned", "CPRPNProposer", "rs-rrtstar-masked"),
}


def _check_name(name: str) -> None:
    if name not in PLANNERS:
        raise ConfigError(f"unknown planner {name!r}; choose one of: {', '.join(PLANNERS)}")


def _load(module: str, attr: str):
    return getattr(importlib.import_module(module), attr)


@functools.cache
def capabilities(name: str) -> Capabilities:
    """What planner ``name`` can do, from its class's declaration (a composition: its parts'),
    without building it; imports that planner's modules only. ConfigError for an unknown name."""
    _check_name(name)
    if name in COMPOSED:
        module, proposer, inner = COMPOSED[name]
        return Capabilities.composed(_load(module, proposer).capabilities, capabilities(inner))
    module, attr, _ = PLANNERS[name]
    declared = getattr(_load(module, attr), "capabilities", None)
    if not isinstance(declared, Capabilities):
        raise TypeError(f"planner {name!r}: {module}.{attr} declares no Capabilities (its class attribute "
                        f"'capabilities'), and the registry names no parts for it (COMPOSED)")
    return declared


def planners_with(capability: str) -> list[str]:
    """The registered names (in registry order) whose planner has ``capability`` (a field of
    :class:`~cprpn.planning.capabilities.Capabilities`, e.g. "weighted"); imports every
    planner's module, so callers list them when they must (a refusal, a listing), not per query."""
    if capability not in FIELDS:
        raise ValueError(f"unknown capability {capability!r}; one of: {', '.join(FIELDS)}")
    return [n for n in PLANNERS if getattr(capabilities(n), capability)]


def planner_names() -> list[str]:
    return list(PLANNERS)


def get_planner(name: str, **kwargs):
    """Instantiate the planner registered as ``name``; extra kwargs go to its constructor (or
    factory)."""
    _check_name(name)
    module, cls, fixed = PLANNERS[name]
    return _load(module, cls)(**{**fixed, **kwargs})
