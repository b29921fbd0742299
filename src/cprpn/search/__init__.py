"""Exact planners and segment geometry: supercover line of sight, 8-connected A*, distance
fields, Lazy Theta* and the exact any-angle optimum (visibility graph over obstacle corners)."""
from cprpn.search.anyangle import CornerGraph, corner_graph, theta_star, visibility_graph_shortest
from cprpn.search.astar import SearchResult, astar, distance_field, free_components, reachable
from cprpn.search.geometry import (
    first_blocked_segment, line_of_sight, path_cells, path_collision_free, polyline_length,
    supercover_cells,
)

__all__ = [
    "CornerGraph", "SearchResult", "astar", "corner_graph", "distance_field",
    "first_blocked_segment", "free_components", "line_of_sight", "path_cells",
    "path_collision_free", "polyline_length", "reachable", "supercover_cells", "theta_star",
    "visibility_graph_shortest",
]
