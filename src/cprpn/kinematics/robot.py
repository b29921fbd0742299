"""Robot models and footprints for planning in (x, y, θ).

Heading convention (as ROS): θ is in radians in the map frame, counter-clockwise from +x
with y up, also when points are pixels. Pixel rows grow downwards, so in pixel coordinates
(x = column, y = row) heading θ moves ``(cos θ, −sin θ)``: :func:`step_px` is the one place that
says so, and every module of this package goes through it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from cprpn.errors import ConfigError

MODELS = ("holonomic", "car", "dubins")  # car: Reeds–Shepp (forward and reverse); dubins: forward
FOOTPRINTS = ("disk", "rectangle")
DEFAULT_TURNING_RADIUS_M = 0.5  # car / dubins without a turning radius (a small AMR's, as Smac's 0.4)
# Turning radii above this are refused (a long truck turns on ~12 m; 1e9 is a typo, not a robot);
# a radius larger than the map's diagonal is refused by the Problem (no turn fits on the map).
MAX_TURNING_RADIUS_M = 100.0
DEFAULT_FOOTPRINT_M = (0.5, 0.3)  # L, W of the rectangle the CLI, bench and viewer offer (a small AMR's)


@nb.njit(cache=True)
def step_px(theta):
    """Unit motion ``(dx, dy)`` in pixel coordinates of heading ``theta`` (scalar or array).

    Compiled so that numba kernels and numpy callers share the same convention.
    """
    return np.cos(theta), -np.sin(theta)


def _positive(name: str, value: float) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{name} must be a positive number of metres, got {value!r}") from None
    if not math.isfinite(value) or value <= 0.0:
        raise ConfigError(f"{name} must be a positive number of metres, got {value!r}")
    return value


@dataclass(frozen=True)
class Footprint:
    """A disk centred on the reference point, or an oriented rectangle.

    Build with :meth:`disk` or :meth:`rectangle`. ``offset_m`` is how far the rectangle's centre
    lies ahead of the reference point along the heading (0: the pose is the centre; a car whose
    pose is its rear axle has a positive offset).
    """

    kind: str            # "disk" or "rectangle"
    radius_m: float = 0.0  # disk radius (disk only)
    length_m: float = 0.0  # extent along the heading (rectangle only)
    width_m: float = 0.0   # extent across the heading (rectangle only)
    offset_m: float = 0.0  # rectangle centre ahead of the reference point (rectangle only)

    def __post_init__(self) -> None:
        if self.kind not in FOOTPRINTS:
            raise ConfigError(f"footprint kind must be one of {FOOTPRINTS}, got {self.kind!r}")
        if self.kind == "disk":
            _positive("footprint radius", self.radius_m)
            if self.length_m or self.width_m or self.offset_m:
                raise ConfigError("a disk footprint takes only a radius")
        else:
            _positive("footprint length", self.length_m)
            _positive("footprint width", self.width_m)
            if self.radius_m:
                raise ConfigError("a rectangle footprint takes no radius")
            if not math.isfinite(self.offset_m):
                raise ConfigError(f"footprint offset must be finite, got {self.offset_m!r}")

    @classmethod
    def disk(cls, radius_m: float) -> Footprint:
        return cls("disk", radius_m=float(radius_m))

    @classmethod
    def rectangle(cls, length_m: float, width_m: float, offset_m: float = 0.0) -> Footprint:
        return cls("rectangle", length_m=float(length_m), width_m=float(width_m),
                   offset_m=float(offset_m))

    @property
    def inscribed_radius_m(self) -> float:
        """Largest disk about the reference point inside the footprint at every heading (0 when
        the reference point lies outside the rectangle): inflating the map by it keeps a 2-D
        heuristic admissible."""
        if self.kind == "disk":
            return self.radius_m
        return max(0.0, min(self.length_m / 2 - abs(self.offset_m), self.width_m / 2))

    @property
    def circumscribed_radius_m(self) -> float:
        """Smallest disk about the reference point that holds the footprint at every heading."""
        if self.kind == "disk":
            return self.radius_m
        return math.hypot(self.length_m / 2 + abs(self.offset_m), self.width_m / 2)

    def polygon_px(self, x, y, theta, resolution_m: float) -> np.ndarray:
        """(4, 2) corners (x, y) in pixel coordinates of the rectangle at pose (x, y, θ):
        front-left, rear-left, rear-right, front-right (counter-clockwise in the map frame).
        Array poses (shape S) give ``(*S, 4, 2)``, so a validator builds all its polygons at once."""
        if self.kind != "rectangle":
            raise ConfigError("polygon_px needs a rectangle footprint")
        x, y, theta = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (x, y, theta)))
        shape = x.shape
        x, y, theta = (np.ascontiguousarray(v).reshape(-1, 1) for v in (x, y, theta))  # (N, 1)
        ux, uy = step_px(theta)   # along the heading
        nx, ny = step_px(theta + math.pi / 2)  # to the robot's left
        along = np.array([1.0, -1.0, -1.0, 1.0]) * (self.length_m / 2 / resolution_m)
        left = np.array([1.0, 1.0, -1.0, -1.0]) * (self.width_m / 2 / resolution_m)
        ahead = self.offset_m / resolution_m
        corners = np.stack([x + (ahead + along) * ux + left * nx,
                            y + (ahead + along) * uy + left * ny], axis=-1)  # (N, 4, 2)
        return corners.reshape(*shape, 4, 2)


@dataclass(frozen=True)
class Robot:
    """A motion model with its minimum turning radius and footprint: the query every kinematic
    planner and the validator see."""

    model: str               # "holonomic", "car" (Reeds–Shepp) or "dubins" (forward only)
    turning_radius_m: float  # > 0 for car and dubins, 0 for holonomic
    footprint: Footprint

    def __post_init__(self) -> None:
        if self.model not in MODELS:
            raise ConfigError(f"robot model must be one of {MODELS}, got {self.model!r}")
        if not isinstance(self.footprint, Footprint):
            raise ConfigError(f"robot footprint must be a Footprint, "
                              f"got {type(self.footprint).__name__}")
        if self.model == "holonomic":
            if self.turning_radius_m != 0:
                raise ConfigError(f"a holonomic robot has turning radius 0, "
                                  f"got {self.turning_radius_m!r}")
        else:
            _positive(f"turning radius of a {self.model} robot", self.turning_radius_m)
            if self.turning_radius_m > MAX_TURNING_RADIUS_M:
                raise ConfigError(f"turning radius {self.turning_radius_m:g} m is above the "
                                  f"{MAX_TURNING_RADIUS_M:g} m maximum")

    @property
    def reverse(self) -> bool:
        """Whether the model drives backwards (car only; a holonomic robot has no heading to
        drive along, a dubins robot only drives forwards)."""
        return self.model == "car"

    def turning_radius_px(self, resolution_m: float) -> float:
        return self.turning_radius_m / resolution_m

    def check_fits(self, shape: tuple[int, int], resolution_m: float) -> None:
        """ConfigError when the turning radius exceeds the diagonal of a map of ``shape`` pixels
        at ``resolution_m``: no turn of it stays on the map, so a search would only time out."""
        h, w = shape
        diagonal = math.hypot(h, w) * resolution_m
        if self.model != "holonomic" and self.turning_radius_m > diagonal:
            raise ConfigError(f"turning radius {self.turning_radius_m:g} m does not fit the "
                              f"{w * resolution_m:g} x {h * resolution_m:g} m map (diagonal "
                              f"{diagonal:.3g} m)")

    def to_dict(self) -> dict:
        """JSON-ready description (the reports and the services echo the robot they planned for)."""
        f = self.footprint
        shape = {"kind": "disk", "radius_m": f.radius_m} if f.kind == "disk" else \
            {"kind": "rectangle", "length_m": f.length_m, "width_m": f.width_m, "offset_m": f.offset_m}
        return {"model": self.model, "turning_radius_m": self.turning_radius_m, "footprint": shape}


def robot_from_options(model: str = "holonomic", turning_radius_m: float | None = None,
                       footprint=None, radius_m: float = 0.0) -> Robot | None:
    """The robot a user's options describe (the CLI's ``--robot/--turning-radius/--footprint``,
    the services' fields), or None for today's point robot (holonomic, no footprint: the map is
    inflated by its radius instead).

    ``footprint``: None, or (L, W) / (L, W, OFFSET) in metres, a rectangle; without one a car or
    dubins robot is a disk of ``radius_m`` (> 0). ``turning_radius_m`` defaults to
    DEFAULT_TURNING_RADIUS_M for car and dubins and is refused for holonomic.
    """
    if model not in MODELS:
        raise ConfigError(f"robot must be one of {', '.join(MODELS)}, got {model!r}")
    if model == "holonomic":
        if turning_radius_m is not None:
            raise ConfigError("a turning radius applies to a car or dubins robot, not a holonomic one")
        if footprint is not None:
            raise ConfigError("a rectangle footprint needs a car or dubins robot (a holonomic robot is "
                              "a disk: give its radius)")
        return None
    r = _positive("turning radius", DEFAULT_TURNING_RADIUS_M if turning_radius_m is None else turning_radius_m)
    if footprint is None:
        return Robot(model, r, Footprint.disk(_positive("robot radius (the disk footprint)", radius_m)))
    values = list(footprint)
    if len(values) not in (2, 3):
        raise ConfigError(f"footprint must be L,W or L,W,OFFSET in metres, got {footprint!r}")
    return Robot(model, r, Footprint.rectangle(*values))
