"""Shortest obstacle-free curves between poses: Reeds–Shepp (car) and Dubins (dubins), through
OMPL's state spaces; a straight line for a holonomic robot.

Poses are (x, y, θ) in pixel coordinates with the issue-20 heading (θ counter-clockwise from +x
with y up, so heading θ moves (cos θ, −sin θ) in (column, row)). OMPL's SE(2) is y-up: pixel
(x, y, θ) is OMPL (x, −y, θ), which keeps θ and the turning sense as they are.
"""
from __future__ import annotations

import math
from collections import deque
from functools import lru_cache

import numpy as np

from cprpn.errors import ConfigError
from cprpn.kinematics import robot as _robot
from cprpn.kinematics.robot import MODELS
from cprpn.kinematics.space import SAMPLE_STEP_PX, TWO_PI, ompl_state_space, wrap_angle

_CUSP_EPS_T = 1e-9  # curve fraction used to read the direction of motion just after a point


@lru_cache(maxsize=64)
def _space(model: str, turning_radius_px: float):
    """One shared OMPL space per (model, radius), for distances and interpolation only (no
    bounds are set on it)."""
    return ompl_state_space(model, turning_radius_px)


def _check(model: str, turning_radius_px: float) -> None:
    if model not in MODELS:
        raise ConfigError(f"robot model must be one of {MODELS}, got {model!r}")
    if model != "holonomic" and not (math.isfinite(turning_radius_px) and turning_radius_px > 0):
        raise ConfigError(f"turning radius must be a positive number of pixels, "
                          f"got {turning_radius_px!r}")


def _state(space, pose):
    s = space.allocState()
    s.setXY(float(pose[0]), -float(pose[1]))
    s.setYaw(float(pose[2]))
    return s


def curve_length(model: str, turning_radius_px: float, a, b) -> float:
    """Length in pixels of the shortest obstacle-free curve from pose ``a`` to pose ``b``
    (Reeds–Shepp for ``car``, Dubins for ``dubins``, Euclidean for ``holonomic``): the
    obstacle-free part of a Hybrid-A* heuristic."""
    _check(model, turning_radius_px)
    if model == "holonomic":
        return math.hypot(b[0] - a[0], b[1] - a[1])
    space = _space(model, float(turning_radius_px))
    return float(space.distance(_state(space, a), _state(space, b)))


TABLE_VERSION = 1  # bump when the table's layout or meaning changes (names the cache file)


def curve_length_table(model: str, turning_radius_px: float, n_bins: int, extent_px: int,
                       deadline=None) -> np.ndarray:
    """float32 (2E + 1, 2E + 1, n_bins), E = ``extent_px``: ``T[E + u, E + v, k]`` is the length
    of the shortest obstacle-free curve from pose (0, 0, 0) to (u, v, k·2π/n) in the robot's own
    frame (u ahead, v to the left, y up; pixels): the obstacle-free half of the Hybrid-A*
    heuristic, looked up in the search (OMPL is not callable from compiled code).

    Built once with OMPL and the model's symmetries — the mirror (u, −v, −φ) for both, and for
    a car the reversed drive (−u, v, −φ) — then kept on disk (:func:`cprpn.fsutil.cache_dir`,
    written atomically) and in memory. ``deadline`` (a :class:`cprpn.planning.stop.Deadline`)
    is checked while a table is built; a build it interrupts is kept and the next call goes on
    from there, so short limits still finish it over a few calls.
    """
    _check(model, turning_radius_px)
    if model == "holonomic" or int(n_bins) != n_bins or n_bins < 1 or int(extent_px) != extent_px or extent_px < 1:
        raise ConfigError(f"a curve-length table needs a car or dubins model, n_bins >= 1 and extent >= 1 px, "
                          f"got {model!r}, {n_bins!r}, {extent_px!r}")
    key = (model, round(float(turning_radius_px), 6), int(n_bins), int(extent_px))
    t = _TABLES.get(key)
    if t is None:
        t = _load(*key)
        if t is None:
            t = _build(key, deadline)
        while len(_TABLES) >= _TABLES_KEPT:
            _TABLES.pop(next(iter(_TABLES)))
        _TABLES[key] = t
    return t


_TABLES: dict[tuple, np.ndarray] = {}   # tables loaded or built in this process
_TABLES_KEPT = 8
_PARTIAL: dict[tuple, tuple[np.ndarray, int]] = {}  # builds a deadline interrupted: (table, next row)


def _table_path(model: str, r: float, n_bins: int, e: int):
    from cprpn.fsutil import cache_dir

    return cache_dir("curves") / f"{model}-r{r:g}-b{n_bins}-e{e}-v{TABLE_VERSION}.npy"


def _load(model: str, r: float, n_bins: int, e: int) -> np.ndarray | None:
    try:
        t = np.load(_table_path(model, r, n_bins, e))
    except (OSError, ValueError):
        return None
    if t.shape != (2 * e + 1, 2 * e + 1, n_bins) or t.dtype != np.float32:
        return None
    t.flags.writeable = False
    return t


def _build(key: tuple, deadline) -> np.ndarray:
    """The table of ``key`` from OMPL, row by row of u, resuming an interrupted build; the
    deadline is checked before each row (its DeadlineExceeded leaves the rows done in _PARTIAL)."""
    from cprpn.fsutil import atomic_path

    model, r, n_bins, e = key
    car = model == "car"
    t, u0 = _PARTIAL.pop(key, (None, None))
    if t is None:
        t, u0 = np.empty((2 * e + 1, 2 * e + 1, n_bins), np.float32), 0 if car else -e
    space = _space(model, r)
    a, b = space.allocState(), space.allocState()
    a.setXY(0.0, 0.0)
    a.setYaw(0.0)
    for u in range(u0, e + 1):
        if deadline is not None and deadline.expired():
            _PARTIAL[key] = (t, u)
            deadline.check("the curve-length table")
        for v in range(0, e + 1):
            for k in range(n_bins):
                b.setXY(float(u), float(v))
                b.setYaw(k * TWO_PI / n_bins)
                d = space.distance(a, b)
                t[e + u, e + v, k] = t[e + u, e - v, -k % n_bins] = d
                if car:
                    t[e - u, e + v, -k % n_bins] = t[e - u, e - v, k] = d
    try:
        with atomic_path(_table_path(*key)) as tmp:
            np.save(tmp, t)
    except OSError:
        pass  # a read-only cache only costs the next process the build
    t.flags.writeable = False
    return t


def sample_curve(model: str, turning_radius_px: float, a, b, step_px: float = SAMPLE_STEP_PX) -> np.ndarray:
    """(N, 4) poses [x, y, θ, direction] along the shortest curve from ``a`` to ``b``, pixel
    coordinates, at most ``step_px`` of travel apart, starting exactly at ``a`` and ending
    at ``b``; θ is the body heading, unwrapped (continuous).

    ``direction[i]`` is how the robot moves from pose i − 1 to pose i (+1 forward, −1 reverse,
    derived from the motion against the heading); ``direction[0]`` repeats ``direction[1]``.
    Every cusp (where a Reeds–Shepp curve changes direction) is one of the poses, found by
    bisection, so each step between poses is driven in one direction.
    """
    _check(model, turning_radius_px)
    if not (math.isfinite(step_px) and step_px > 0):
        raise ConfigError(f"step must be a positive number of pixels, got {step_px!r}")
    a = np.asarray(a, dtype=float)[:3]
    b = np.asarray(b, dtype=float)[:3]
    if model == "holonomic":
        return _sample_line(a, b, step_px)
    r = float(turning_radius_px)
    space = _space(model, r)
    sa, sb, tmp = _state(space, a), _state(space, b), space.allocState()
    length = float(space.distance(sa, sb))

    def at(t: float) -> tuple[float, float, float]:
        space.interpolate(sa, sb, t, tmp)
        return tmp.getX(), -tmp.getY(), tmp.getYaw()

    if length == 0.0:
        return np.array([[*a, 1.0], [*a, 1.0]])
    # pieces no longer than the step nor the radius (so that the chord test below holds)
    n = max(1, math.ceil(length / min(step_px, r)))
    ts = [j / n for j in range(n + 1)]
    pts = [at(t) for t in ts]
    if model == "car":
        ts, pts = _insert_cusps(at, ts, pts, length, r)
    poses = np.empty((len(ts), 4))
    poses[:, :3] = pts
    poses[0, :3] = a
    poses[-1, :2] = b[:2]
    poses[:, 2] = np.unwrap(poses[:, 2])
    poses[-1, 2] = b[2] + TWO_PI * round((poses[-1, 2] - b[2]) / TWO_PI)
    poses[:, 3] = 1.0
    if model == "car":
        for i in range(1, len(ts)):
            poses[i, 3] = _direction(at, ts[i - 1], poses[i - 1], poses[i])
        poses[0, 3] = poses[1, 3]
    return poses


def _direction(at, t0: float, p0, p1) -> float:
    """+1 when the motion from p0 to p1 runs along the heading, -1 when against it; a step too
    short to tell is read from the motion just after t0."""
    mid = p0[2] + 0.5 * wrap_angle(p1[2] - p0[2])
    dx, dy = p1[0] - p0[0], p1[1] - p0[1]
    if math.hypot(dx, dy) < 1e-7:
        return _direction_after(at, t0)
    ux, uy = _robot.step_px(mid)
    return 1.0 if dx * ux + dy * uy >= 0 else -1.0


def _direction_after(at, t: float) -> float:
    """Sign of the motion against the heading over a tiny step from t (ending at t = 1)."""
    t0 = min(t, 1.0 - _CUSP_EPS_T)
    x0, y0, th = at(t0)
    x1, y1, _ = at(t0 + _CUSP_EPS_T)
    ux, uy = _robot.step_px(th)
    return 1.0 if (x1 - x0) * ux + (y1 - y0) * uy >= 0 else -1.0


def _insert_cusps(at, ts: list[float], pts: list, length: float, r: float):
    """Add the cusps of a Reeds–Shepp curve to the samples.

    A piece of curve of length l driven in one direction with curvature <= 1/r has a chord of
    at least 2 r sin(l / 2r) (for l <= π r); a piece whose chord is shorter turns back inside,
    so it holds a cusp, found by bisection on the direction of motion. Both halves are tested
    again, which also finds two cusps in one piece.
    """
    pieces = deque((ts[k], ts[k + 1], pts[k], pts[k + 1]) for k in range(len(ts) - 1))
    out_t, out_p = [ts[0]], [pts[0]]
    while pieces:
        t0, t1, p0, p1 = pieces.popleft()
        arc = (t1 - t0) * length
        chord = math.hypot(p1[0] - p0[0], p1[1] - p0[1])
        one_way = chord >= 2 * r * math.sin(arc / (2 * r)) * (1 - 1e-9) - 1e-9
        tc = None if one_way or arc < 1e-9 else _bisect_cusp(at, t0, t1)
        if tc is not None and not (t0 + 1e-12 < tc < t1 - 1e-12):
            tc = None  # the direction flips at an end of the piece: that end is the cusp already
        if tc is None:  # no cusp (or a reverse piece too short to find): keep the piece
            out_t.append(t1)
            out_p.append(p1)
            continue
        pc = at(tc)
        pieces.extendleft([(tc, t1, pc, p1), (t0, tc, p0, pc)])
    return out_t, out_p


def _bisect_cusp(at, t0: float, t1: float) -> float | None:
    d0 = _direction_after(at, t0)
    hi = None
    for f in (1.0, 0.5, 0.25, 0.75, 0.125, 0.375, 0.625, 0.875):
        t = t0 + f * (t1 - t0)
        if t > t0 and _direction_after(at, t) != d0:
            hi = t
            break
    if hi is None:
        return None
    lo = t0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if _direction_after(at, mid) == d0:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-13:
            break
    return hi


def _sample_line(a: np.ndarray, b: np.ndarray, step: float) -> np.ndarray:
    """Holonomic: straight line, heading turned linearly along it by the shorter way."""
    n = max(1, math.ceil(math.hypot(b[0] - a[0], b[1] - a[1]) / step))
    f = np.linspace(0.0, 1.0, n + 1)
    poses = np.empty((n + 1, 4))
    poses[:, 0] = a[0] + f * (b[0] - a[0])
    poses[:, 1] = a[1] + f * (b[1] - a[1])
    poses[:, 2] = a[2] + f * wrap_angle(b[2] - a[2])
    poses[:, 3] = 1.0
    return poses
