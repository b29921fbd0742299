"""cprpn: learned corridor prediction (CP-RPN) + in-region planning for mobile robots.

The public Python API, re-exported lazily (``import cprpn`` stays light; torch and OMPL load
only when a name that needs them is first used)::

    grid = cprpn.load_map("map.yaml").inflate(0.1)        # any supported format, radius in m
    result = cprpn.plan(grid, (40, 60), (400, 420), planner="cprpn")
    cprpn.validate_path(grid.free, result.path, (40, 60), (400, 420)).ok
"""
from __future__ import annotations

from cprpn._lazy import lazy_exports
import os

__version__ = "0.1.0"

# OpenMP threads that spin while waiting stall inference 4-20x beside other busy processes (a
# robot computer always has some); passive waiting costs nothing measurable when idle. It must be
# set before torch loads its OpenMP runtime, hence here; an explicit setting is kept.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

_EXPORTS = {
    # maps
    "OccupancyGrid": "cprpn.maps.grid", "inflate_mask": "cprpn.maps.grid",
    "load_map": "cprpn.maps.io", "save_map": "cprpn.maps.io", "load_scen": "cprpn.maps.io",
    "random_forest": "cprpn.maps.forest",
    # exact planners and geometry
    "astar": "cprpn.search.astar", "distance_field": "cprpn.search.astar", "SearchResult": "cprpn.search.astar",
    "theta_star": "cprpn.search.anyangle", "visibility_graph_shortest": "cprpn.search.anyangle",
    "line_of_sight": "cprpn.search.geometry", "path_collision_free": "cprpn.search.geometry",
    # planning
    "plan": "cprpn.planning.api", "PlanResult": "cprpn.planning.base", "Status": "cprpn.planning.base",
    "Problem": "cprpn.planning.problem", "time_limit": "cprpn.planning.stop",
    "first_solution": "cprpn.planning.stop", "cost_below": "cprpn.planning.stop",
    "iterations": "cprpn.planning.stop",
    "get_planner": "cprpn.planning.registry", "planner_names": "cprpn.planning.registry",
    "RegionPlanner": "cprpn.planning.region", "LearnedPlanner": "cprpn.planning.learned",
    "validate_path": "cprpn.planning.validate", "path_metrics": "cprpn.planning.metrics",
    "shortcut": "cprpn.planning.smooth", "smooth": "cprpn.planning.smooth",
    # data
    "build_dataset": "cprpn.data.build", "CorridorDataset": "cprpn.data.store",
    "encode_input": "cprpn.data.encoding", "corridor_mask": "cprpn.data.encoding",
    # model
    "build_model": "cprpn.models.cprpn", "load_model": "cprpn.models.checkpoint",
    # errors
    "CprpnError": "cprpn.errors", "InvalidPointError": "cprpn.errors", "MapFormatError": "cprpn.errors",
    "DatasetError": "cprpn.errors", "WeightsError": "cprpn.errors", "ConfigError": "cprpn.errors",
}
__all__ = sorted(_EXPORTS) + ["__version__"]


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
