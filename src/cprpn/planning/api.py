"""The one planning entry point: validate the query, pick a planner, plan, and report.

``plan`` is what library users call; ``plan_report`` turns a result into the JSON-ready record
the CLI writes (result + metrics + independent validation). The default planner is decided in
``default_planner`` only: ``plan()``, ``cprpn plan`` and the services all take it from there.
"""
from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np

from cprpn.errors import ConfigError, CprpnError
from cprpn.maps.grid import OccupancyGrid
from cprpn.planning.base import PlannerBase, PlanResult, Planner, strict_json
from cprpn.planning.problem import Problem
from cprpn.planning.registry import get_planner
from cprpn.planning.stop import StopCondition
from cprpn.search.geometry import as_free_mask

FALLBACK_PLANNER = "anyangle"  # used while no trained CP-RPN weights ship with the package
KINEMATIC_FALLBACK = "hybrid-astar"  # ... and its kinematic (car, dubins) counterpart


def default_planner(kinematic: bool = False) -> str:
    """"auto" (per query the faster of exact A* and CP-RPN's corridor,
    :mod:`cprpn.planning.auto`) when the learned planner and its shipped weights are installed,
    else "anyangle"; for a kinematic robot (car, dubins) "cprpn-hybrid", else "hybrid-astar".

    Looks at the package's weights folder first, so that without weights torch is not imported.
    """
    learned, fallback = ("cprpn-hybrid", KINEMATIC_FALLBACK) if kinematic else ("auto", FALLBACK_PLANNER)
    if importlib.util.find_spec("cprpn.planning.learned") is None:
        return fallback
    weights_dir = Path(__file__).resolve().parents[1] / "weights"
    if not any(weights_dir.glob("*.pt")):
        return fallback
    try:
        from cprpn.models.checkpoint import default_weights_path
        return learned if Path(default_weights_path()).is_file() else fallback
    except (ImportError, CprpnError, OSError):
        return fallback


def free_mask(free_or_grid) -> np.ndarray:
    """The bool free mask of an OccupancyGrid (as given: inflate first) or of a mask array."""
    if isinstance(free_or_grid, OccupancyGrid):
        return free_or_grid.free
    return as_free_mask(free_or_grid)


def plan(free_or_grid, start, goal, planner: str | Planner | None = None,
         region: np.ndarray | None = None, stop: StopCondition | None = None,
         **planner_kwargs) -> PlanResult:
    """Plan a path from ``start`` to ``goal`` ((x, y) pixels) on an inflated grid or free mask.

    ``planner`` is a registry name (see cprpn.planning.registry) built with ``planner_kwargs``, or
    a ready planner instance; None (the default) is :func:`default_planner`, the same planner
    ``cprpn plan``, the HTTP service and the ROS node use when none is named ("cprpn" where the
    trained weights ship). ``region`` goes to the planner in the role it reads (a corridor for
    the region planner, a restriction for masked planners). ``stop`` is a
    :mod:`cprpn.planning.stop` condition (None: the planner's default). Raises InvalidPointError
    naming "start" or "goal" when a point is outside the map or blocked, ConfigError for a bad
    planner or region.
    """
    problem = Problem(free_or_grid, start, goal)
    if planner is None:
        planner = default_planner()
    if isinstance(planner, str):
        planner = get_planner(planner, **planner_kwargs)
    elif planner_kwargs:
        raise ConfigError("planner options can only be given together with a planner name")
    if not callable(getattr(planner, "solve", None)):
        raise ConfigError(f"{planner!r} is not a planner (it has no solve method)")
    if region is not None:  # in the role the planner reads (PlannerBase.given); a corridor otherwise
        problem = planner.given(problem, region) if isinstance(planner, PlannerBase) else \
            problem.with_region(region)
    return planner.solve(problem, stop)


def metre_points(grid: OccupancyGrid, *points) -> tuple[tuple[float, ...], ...]:
    """Map-metre points (x, y), or poses (x, y, θ: the same in both frames), as pixel ones of
    ``grid`` (``--units m``, the services' ``"units": "m"``)."""
    return tuple((*(float(v) for v in grid.world_to_pixel(np.array(p[:2], dtype=float))[0]),
                  *(float(v) for v in p[2:])) for p in points)


def plan_report(free_or_grid, result: PlanResult, start, goal, *,
                reference_length: float | None = None, robot=None, resolution: float | None = None) -> dict:
    """Strict-JSON record of a plan: ``result.to_dict`` (metres too when given a grid) plus
    ``metrics`` (planning.metrics; ``ratio`` only with a ``reference_length``) and
    ``validation`` (the independent validator: for a kinematic ``robot`` the kinematic checker of
    the result's poses, with ``start`` / ``goal`` poses (x, y, θ), else the 2-D one), and the
    ``robot`` when there is one. The same record for the CLI and the services."""
    from cprpn.planning.metrics import path_metrics  # here: scipy's spatial index, reports only
    from cprpn.planning.validate import validate_path

    grid = free_or_grid if isinstance(free_or_grid, OccupancyGrid) else None
    free = free_mask(free_or_grid)
    d = result.to_dict(grid)
    if robot is not None:
        d["robot"] = robot.to_dict()  # the robot it planned for
    d["start_px"] = [float(v) for v in start]  # (x, y) or a pose (x, y, θ)
    d["goal_px"] = [float(v) for v in goal]
    if result.success:
        d["metrics"] = path_metrics(free, result.path, reference_length=reference_length,
                                    resolution=grid.resolution if grid is not None else None)
        if reference_length is None:
            d["metrics"].pop("ratio", None)  # no reference asked for: no meaningless null
        if robot is not None and result.poses is not None:
            from cprpn.kinematics.validate import validate_kinematic_path

            res = grid.resolution if grid is not None else resolution
            k = validate_kinematic_path(free, res, robot, result.poses, start, goal)
            d["validation"] = {"ok": k.ok, "reason": k.reason, "first_bad_index": k.first_bad_index,
                               "cusps": k.cusps, "length_px": k.length_px,
                               "max_curvature_per_px": k.max_curvature_per_px}
        else:
            rep = validate_path(free, result.path, start, goal)
            d["validation"] = {"ok": rep.ok, "reason": rep.reason, "first_bad_segment": rep.first_bad_segment}
    else:
        d["metrics"] = None
        d["validation"] = None
    return strict_json(d)
