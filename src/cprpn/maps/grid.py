"""The one occupancy-grid type every module shares (DESIGN §2) and robot-radius inflation."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cprpn.errors import InvalidPointError, MapFormatError

Point = tuple[float, float]

# The robot radius every command and the dataset inflate by unless told otherwise: the paper's
# point robot grown to 0.1 m (2 px at the forests' 0.05 m/px). Callers pass "not given" (None).
ROBOT_RADIUS_M = 0.1
MAX_ROBOT_RADIUS_M = 10.0  # a larger "robot" blocks every map we know; one bound for every interface
DEFAULT_RESOLUTION_M = 0.05  # m/px of a map that states none (the forests' resolution, DESIGN §2)


def check_robot_radius(value, name: str = "robot radius") -> float:
    """``value`` as a robot radius in metres, [0, MAX_ROBOT_RADIUS_M], else ConfigError naming
    ``name`` (e.g. ``--robot-radius-m``). The one check the CLI, ROS node and HTTP service use;
    an int is accepted (``robot_radius:=1`` is a ROS habit), a bool or a string is not."""
    from cprpn.errors import ConfigError

    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))
    v = float(value) if ok else float("nan")
    if not (np.isfinite(v) and 0.0 <= v <= MAX_ROBOT_RADIUS_M):
        raise ConfigError(f"{name} must be a number of metres in [0, {MAX_ROBOT_RADIUS_M:g}], got {value!r}")
    return v


@dataclass(frozen=True)
class OccupancyGrid:
    """A 2-D occupancy grid.

    ``occupied[row, col]`` is True for blocked cells; row 0 is the top of the map (image order).
    ``resolution`` is metres per pixel and ``origin`` the (x, y) in metres of the lower-left corner
    of the lower-left pixel, as ROS map_server defines it.
    """

    occupied: np.ndarray
    resolution: float = DEFAULT_RESOLUTION_M
    origin: tuple[float, float] = (0.0, 0.0)
    meta: dict = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        occ = np.asarray(self.occupied)
        if occ.ndim != 2 or occ.shape[0] < 1 or occ.shape[1] < 1:
            raise MapFormatError(f"occupancy grid must be a non-empty 2-D array, got shape {occ.shape}")
        if not np.isfinite(self.resolution) or self.resolution <= 0:
            raise MapFormatError(f"resolution must be a positive number of metres per pixel, got {self.resolution}")
        object.__setattr__(self, "occupied", np.ascontiguousarray(occ, dtype=bool))
        object.__setattr__(self, "origin", (float(self.origin[0]), float(self.origin[1])))

    @property
    def free(self) -> np.ndarray:
        """Boolean mask of traversable cells (a fresh array)."""
        return ~self.occupied

    @property
    def shape(self) -> tuple[int, int]:
        return self.occupied.shape  # (H, W)

    @property
    def height(self) -> int:
        return self.occupied.shape[0]

    @property
    def width(self) -> int:
        return self.occupied.shape[1]

    def inflate(self, radius_m: float | None = None) -> "OccupancyGrid":
        """Grid with obstacles grown by an exact Euclidean disk of ``radius_m`` metres (None:
        :data:`ROBOT_RADIUS_M`)."""
        radius_m = ROBOT_RADIUS_M if radius_m is None else radius_m
        return OccupancyGrid(inflate_mask(self.occupied, radius_m / self.resolution),
                             self.resolution, self.origin, dict(self.meta, inflation_m=float(radius_m)))

    def pixel_to_world(self, points: np.ndarray) -> np.ndarray:
        """(N, 2) pixel points (x = col, y = row) to (N, 2) map metres (x right, y up)."""
        p = np.asarray(points, dtype=float).reshape(-1, 2)
        x = self.origin[0] + (p[:, 0] + 0.5) * self.resolution
        y = self.origin[1] + (self.height - p[:, 1] - 0.5) * self.resolution
        return np.stack([x, y], axis=1)

    def world_to_pixel(self, points: np.ndarray) -> np.ndarray:
        """(N, 2) map metres to (N, 2) pixel points; inverse of :meth:`pixel_to_world`."""
        p = np.asarray(points, dtype=float).reshape(-1, 2)
        x = (p[:, 0] - self.origin[0]) / self.resolution - 0.5
        y = self.height - 0.5 - (p[:, 1] - self.origin[1]) / self.resolution
        return np.stack([x, y], axis=1)


def inflate_mask(occupied: np.ndarray, radius_px: float) -> np.ndarray:
    """Occupied mask grown so every cell whose centre lies within ``radius_px`` of an occupied
    cell centre becomes occupied (exact Euclidean distance, OpenCV's precise transform)."""
    occ = np.asarray(occupied, dtype=bool)
    if not np.isfinite(radius_px) or radius_px < 0:
        raise ValueError(f"inflation radius must be >= 0, got {radius_px} px")
    if radius_px == 0 or not occ.any():
        return occ.copy()
    import cv2  # here, not at import: OpenCV costs ~0.3 s of start-up that most commands never need

    dist = cv2.distanceTransform((~occ).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    return dist <= radius_px + 1e-6


def as_point(p) -> Point:
    """Coerce a 2-sequence to a float (x, y) tuple."""
    a = np.asarray(p, dtype=float).reshape(-1)
    if a.size != 2:
        raise ValueError(f"a point is (x, y), got {p!r}")
    return float(a[0]), float(a[1])


def point_cell(p: Point) -> tuple[int, int]:
    """(row, col) of the pixel containing point (x, y); pixel centres are integers."""
    return int(np.floor(p[1] + 0.5)), int(np.floor(p[0] + 0.5))


def point_pixels(p: Point) -> tuple[set[int], set[int]]:
    """(rows, cols) of the pixels a point touches: every pixel whose closed square contains it
    (DESIGN §2): one pixel, or two or four when it lies exactly on a pixel border (e.g. round
    metre values on a 0.05 m grid)."""
    x, y = p
    return ({int(np.floor(y + 0.5)), int(np.ceil(y - 0.5))},
            {int(np.floor(x + 0.5)), int(np.ceil(x - 0.5))})


def check_point(free: np.ndarray, p, name: str = "point", inflated_m: float = 0.0) -> Point:
    """Validate that ``p`` = (x, y) lies inside the map on a free cell; raise InvalidPointError
    (which says the obstacles were inflated only when ``inflated_m`` > 0)."""
    try:
        x, y = as_point(p)
    except (TypeError, ValueError):
        raise InvalidPointError(name, (float("nan"), float("nan")), f"not a valid (x, y) point: {p!r}") from None
    if not (np.isfinite(x) and np.isfinite(y)):
        raise InvalidPointError(name, (x, y), "not finite")
    h, w = free.shape
    rows, cols = point_pixels((x, y))
    if not all(0 <= r < h for r in rows) or not all(0 <= c < w for c in cols):
        raise InvalidPointError(name, (x, y), f"outside the {w}x{h} map")
    if not all(free[r, c] for r in rows for c in cols):
        after = f" (after inflation by {inflated_m:g} m)" if inflated_m > 0 else ""
        raise InvalidPointError(name, (x, y), f"inside or touching an obstacle{after}")
    return x, y
