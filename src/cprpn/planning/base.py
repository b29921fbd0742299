"""The one planner interface and result type every planner in cprpn returns (OMPL-style)."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

# Status values a PlanResult can carry.
OK = "ok"                  # a path was found
NO_PATH = "no_path"        # proven: start and goal are not connected in free space
TIMEOUT = "timeout"        # the planner's time budget ran out before a (good enough) path
INVALID = "invalid_input"  # start/goal outside the map or in an obstacle


def empty_path() -> np.ndarray:
    return np.zeros((0, 2), dtype=float)


def path_length(path: np.ndarray) -> float:
    """Euclidean length of an (N, 2) polyline in pixels (0 for < 2 points)."""
    p = np.asarray(path, dtype=float)
    if len(p) < 2:
        return 0.0
    return float(np.sqrt((np.diff(p, axis=0) ** 2).sum(axis=1)).sum())


@dataclass
class PlanResult:
    """What every planner returns; failures are a status, never None or an exception.

    ``path`` is an (N, 2) float array of (x, y) pixel points from start to goal, empty when no
    path was found. ``rung`` is the fallback-ladder rung that produced the path for region-based
    planners (0 = inside the given region; see planning.region), None for the others.
    ``timings`` maps stage name to seconds; ``timings["total"]`` is always present.
    """

    status: str
    path: np.ndarray = field(default_factory=empty_path)
    planner: str = ""
    rung: int | None = None
    region_px: int | None = None
    timings: dict[str, float] = field(default_factory=dict)
    info: dict = field(default_factory=dict)

    @property
    def success(self) -> bool:
        return self.status == OK and len(self.path) >= 1

    @property
    def length_px(self) -> float:
        return path_length(self.path) if self.success else float("inf")

    def to_dict(self, grid=None) -> dict:
        """JSON-ready dict; with an OccupancyGrid also the points in map metres."""
        d = {
            "status": self.status, "success": self.success, "planner": self.planner,
            "length_px": self.length_px if self.success else None,
            "rung": self.rung, "region_px": self.region_px,
            "timings_s": {k: float(v) for k, v in self.timings.items()},
            "path_px": np.asarray(self.path, dtype=float).tolist(),
            "info": _jsonable(self.info),
        }
        if grid is not None:
            d["resolution_m"] = grid.resolution
            d["origin_m"] = list(grid.origin)
            d["length_m"] = self.length_px * grid.resolution if self.success else None
            d["path_m"] = grid.pixel_to_world(self.path).tolist() if self.success else []
        return d


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.floating,)):
        return float(obj)
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    return obj


@runtime_checkable
class Planner(Protocol):
    """A planner plans on an inflated free mask (bool (H, W), True = traversable).

    ``region`` is an optional bool mask of the same shape; planners that do not use one ignore it,
    "masked" planners restrict themselves to it. Start/goal are (x, y) pixel points. Invalid
    start/goal give status INVALID (the planning entry point raises InvalidPointError first).
    """

    name: str

    def plan(self, free: np.ndarray, start, goal, region: np.ndarray | None = None) -> PlanResult:
        ...
