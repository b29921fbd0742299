"""Exact planners and segment geometry: supercover line of sight, 8-connected A*, distance
fields, Lazy Theta* and the exact any-angle optimum (visibility graph over obstacle corners),
windowed local A*, and free-space connectivity (one BFS, components, holes)."""
from cprpn.search.anyangle import CornerGraph, corner_graph, theta_star, visibility_graph_shortest
from cprpn.search.astar import SearchResult, astar, distance_field
from cprpn.search.connectivity import flood, free_components, reachable, small_holes
from cprpn.search.geometry import (
    first_blocked_segment, line_of_sight, path_cells, path_collision_free, polyline_length,
    supercover_cells,
)
from cprpn.search.local import astar_in_window, local_astar

__all__ = [
    "CornerGraph", "SearchResult", "astar", "astar_in_window", "corner_graph", "distance_field",
    "first_blocked_segment", "flood", "free_components", "line_of_sight", "local_astar",
    "path_cells", "path_collision_free", "polyline_length", "reachable", "small_holes",
    "supercover_cells", "theta_star", "visibility_graph_shortest",
]
