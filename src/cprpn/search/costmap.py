"""Nav2 costmaps and the cost-aware search on them.

Why: on a Nav2 costmap the shortest path hugs the inflation zone; Smac's ``cost_penalty`` and
NavFn weigh each move by the cells' cost so paths keep away from walls where the costmap says
so. A costmap's values follow Nav2's scaling of its 0-254 costs to an OccupancyGrid's 0-100:
100 lethal, 99 inscribed (the robot's centre there collides), 1-98 cost, 0 free, -1 unknown (not
the /map rule, which would call 65 and above occupied). A move from u to v costs
``step * (1 + penalty * (cost[u] + cost[v]) / 2)`` with ``cost`` in [0, 1] (1-98 scaled by 98),
``step`` 1 or sqrt(2). With costs >= 0 the octile heuristic stays admissible and consistent, so
the path is optimal for this cost. The graph, the heap, the buffers and the driver are
:mod:`cprpn.search.astar`'s (no corner cutting). The ROS node and ``cprpn plan --costmap`` both
plan through :func:`cost_aware_path`; nothing here needs ROS.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numba as nb
import numpy as np

from cprpn.errors import ConfigError, MapFormatError
from cprpn.maps.grid import OccupancyGrid, point_pixels
from cprpn.search.astar import (
    _DC, _DONE, _DR, _RUNNING, CLOSED, SQRT2, SearchResult, _cell_index, _heap_pop, _heap_update,
    _NEW, _octile, _touch, _trace, run_search, workspace)
from cprpn.search.cancel import Interrupted
from cprpn.search.geometry import as_free_mask

LETHAL, INSCRIBED, UNKNOWN = 100, 99, -1
MAX_COST = 98  # the highest cost a robot may still cross


@dataclass(frozen=True)
class Costmap:
    """Cell values (H, W) int8 in cprpn row order (row 0 the top), -1..100, with the map's
    geometry."""

    values: np.ndarray
    resolution: float
    origin: tuple[float, float]
    frame_id: str = ""
    unknown_blocked: bool = True

    def __post_init__(self) -> None:
        v = np.asarray(self.values)
        bad = (v < UNKNOWN) | (v > LETHAL)
        if v.ndim != 2 or v.size == 0:
            raise MapFormatError(f"costmap must be a non-empty 2-D array, got shape {v.shape}")
        if bad.any():
            raise MapFormatError(f"costmap has {int(bad.sum())} cells outside -1..100 (first: "
                                 f"{int(v[bad][0])})")
        object.__setattr__(self, "values", np.ascontiguousarray(v, dtype=np.int8))

    def blocked(self, inscribed: bool = True) -> np.ndarray:
        """Cells no path may enter: lethal, inscribed and (by default) unknown. Without
        ``inscribed``: for a robot whose own footprint is checked (a car), which the inscribed
        cells would inflate a second time."""
        v = self.values
        return (v >= (INSCRIBED if inscribed else LETHAL)) | ((v == UNKNOWN) & self.unknown_blocked)

    def lethal(self) -> np.ndarray:
        return self.values == LETHAL

    def on_map(self, grid: OccupancyGrid, inscribed: bool = True, **meta) -> OccupancyGrid:
        """``grid`` (the map this costmap is of) with the costmap's :meth:`blocked` cells added
        to its obstacles: what a plan on the costmap runs on (the CLI's and the service's)."""
        return OccupancyGrid(grid.occupied | self.blocked(inscribed), grid.resolution, grid.origin,
                             {**grid.meta, **meta})

    def blocked_grid(self, inscribed: bool = True) -> OccupancyGrid:
        """:meth:`blocked` as a planning grid with the costmap's geometry."""
        return OccupancyGrid(self.blocked(inscribed), self.resolution, self.origin,
                             {"format": "ros-costmap", "frame_id": self.frame_id, "yaw": 0.0})

    def cell_cost(self) -> np.ndarray:
        """Per-cell cost in [0, 1] (float32) for a cost-aware search: cost / 98 on passable
        cells, 1 elsewhere."""
        v = self.values.astype(np.float32)
        return np.where(self.blocked(), 1.0, np.clip(v, 0, MAX_COST) / MAX_COST).astype(np.float32)

    def lethal_distance(self) -> np.ndarray:
        """Distance (px, float32) of every cell to the nearest lethal cell (inf without any)."""
        return lethal_distance(self.lethal())


def lethal_distance(lethal: np.ndarray) -> np.ndarray:
    """Distance (px, float32) of every cell to the nearest ``lethal`` cell (inf without any):
    the field a path's clearance is read from (computed once per map, not per path)."""
    from scipy.ndimage import distance_transform_edt

    lethal = np.asarray(lethal, dtype=bool)
    if not lethal.any():
        return np.full(lethal.shape, np.inf, np.float32)
    return distance_transform_edt(~lethal).astype(np.float32)


def read_costmap(path: str | Path, grid: OccupancyGrid) -> Costmap:
    """A costmap file for ``grid`` (same size): ``.npy`` of Nav2 costmap values (-1..100, row 0
    the top, as cprpn maps), or what Nav2's ``map_saver_cli --mode raw`` writes (a ``.yaml`` with
    ``mode: raw``, or its image: pixel = value, above 100 unknown). MapFormatError says why not."""
    import yaml
    from PIL import Image

    p = Path(path)
    if not p.is_file():
        raise MapFormatError(f"costmap {p}: no such file")
    try:
        if p.suffix.lower() in (".yaml", ".yml"):
            doc = yaml.safe_load(p.read_text(encoding="utf-8"))
            if not isinstance(doc, dict) or str(doc.get("mode", "")).lower() != "raw" \
                    or not isinstance(doc.get("image"), str):
                raise MapFormatError(f"costmap {p}: a costmap YAML must name its image and say "
                                     f"mode: raw (map_saver_cli --mode raw)")
            p = p.parent / doc["image"]
        if p.suffix.lower() == ".npy":
            a = np.load(p, allow_pickle=False)
            if not np.issubdtype(a.dtype, np.integer):
                raise MapFormatError(f"costmap {p}: expected integer values -1..100, got {a.dtype}")
        else:
            with Image.open(p) as im:
                px = np.asarray(im.convert("L"), dtype=np.int16)
            a = np.where(px > LETHAL, UNKNOWN, px)
    except (OSError, ValueError, EOFError, yaml.YAMLError) as e:
        raise MapFormatError(f"costmap {p}: unreadable ({str(e).splitlines()[0]})") from None
    if a.shape != grid.shape:
        raise MapFormatError(f"costmap {p} has shape {a.shape}, the map (rows, columns) "
                             f"{grid.shape}")
    return Costmap(a, grid.resolution, grid.origin)


@nb.njit(cache=True)
def _cost_astar_core(free, cost, penalty, start, goal, dist, parent, hf, hg, hn, pos, stamp, gen,
                     state, budget):
    """Resumable best-first search (see ``astar._astar_core``) with move costs weighed by
    ``cost``; returns the expansions of this call."""
    h, w = free.shape
    gr = goal // w
    gc = goal % w
    size = state[0]
    if state[1] == _NEW:
        _touch(stamp, gen, dist, pos, start)
        dist[start] = 0.0
        size = _heap_update(hf, hg, hn, pos, 0, start, _octile(start // w, start % w, gr, gc), 0.0)
        state[1] = _RUNNING
    expanded = 0
    while size > 0 and expanded < budget:
        u = hn[0]
        size = _heap_pop(hf, hg, hn, pos, size)
        expanded += 1
        if u == goal:
            state[1] = _DONE
            break
        ur = u // w
        uc = u % w
        cu = cost[ur, uc]
        for k in range(8):
            vr = ur + _DR[k]
            vc = uc + _DC[k]
            if vr < 0 or vr >= h or vc < 0 or vc >= w or not free[vr, vc]:
                continue
            step = 1.0
            if k >= 4:
                if not (free[vr, uc] and free[ur, vc]):
                    continue
                step = SQRT2
            v = vr * w + vc
            _touch(stamp, gen, dist, pos, v)
            if pos[v] == CLOSED:
                continue
            gv = dist[u] + step * (1.0 + penalty * 0.5 * (cu + cost[vr, vc]))
            if gv < dist[v]:
                dist[v] = gv
                parent[v] = u
                size = _heap_update(hf, hg, hn, pos, size, v, gv + _octile(vr, vc, gr, gc), gv)
    if size == 0:
        state[1] = _DONE
    state[0] = size
    return expanded


def cost_astar(free: np.ndarray, cost: np.ndarray, start, goal, *, penalty: float,
               should_stop: Callable[[], bool] | None = None) -> SearchResult:
    """The cheapest 8-connected path from the start pixel to the goal pixel on ``free`` with
    cell costs ``cost`` (H, W) in [0, 1] weighed by ``penalty`` >= 0 (0: :func:`astar`'s
    shortest path, ties aside). ``length`` is the path's weighed cost; InvalidPointError as
    :func:`cprpn.search.astar.astar`; ``should_stop`` interrupts it (stopped=True)."""
    f = as_free_mask(free)
    c = np.ascontiguousarray(cost, dtype=np.float32)
    if c.shape != f.shape:
        raise ConfigError(f"cost shape {c.shape} does not match the map {f.shape}")
    p = check_cost_penalty(penalty)
    s = _cell_index(f, start, "start")
    g = _cell_index(f, goal, "goal")
    dist, parent, hf, hg, hn, pos, _, _, stamp, gen = workspace().take(f.size)
    state = np.zeros(2, np.int64)
    expanded, stopped = run_search(
        lambda budget: _cost_astar_core(f, c, p, s, g, dist, parent, hf, hg, hn, pos, stamp, gen,
                                        state, budget),
        state, should_stop)
    if stopped:
        return SearchResult(False, expanded=expanded, stopped=True)
    if stamp[g] != gen or not np.isfinite(dist[g]):
        return SearchResult(False, expanded=expanded)
    return SearchResult(True, _trace(parent, s, g, f.shape[1]), float(dist[g]), expanded)


def warm_up_cost_search() -> None:
    """Run the cost-weighted kernel once on a tiny map, so numba loads (or, the first time,
    compiles) it before any planning clock starts: a service or the CLI calls this with its
    planners' warm-up."""
    cost_astar(np.ones((3, 3), dtype=bool), np.zeros((3, 3), np.float32), (0, 0), (2, 2),
               penalty=1.0)


def check_cost_penalty(value, planner: str | None = None, *, kinematic: bool = False,
                       name: str = "cost_penalty") -> float:
    """A cost penalty: a finite number >= 0, and above 0 only for a registered ``planner`` that
    can weigh cell cost (its ``cost_aware`` capability: A* and auto, the cost-weighted search on
    the whole map, and the corridor planners, the same search inside their corridor) planning
    for a point robot (a kinematic search has no cost-weighted twin); else ConfigError naming
    ``name``. The one check behind ``--cost-penalty``, HTTP's ``cost_penalty`` and the Nav2
    parameters file."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
            or not np.isfinite(value) or value < 0:
        raise ConfigError(f"{name} must be a number >= 0, got {value!r}")
    w = float(value)
    if w > 0 and planner is not None:
        from cprpn.planning.registry import capabilities, planners_with

        if kinematic or not capabilities(planner).cost_aware:
            raise ConfigError(f"{name} applies to the planners {', '.join(planners_with('cost_aware'))} for a "
                              f"point robot, not {planner}{' for a car or dubins robot' if kinematic else ''}")
    return w


CORRIDOR_DILATIONS_PX = (4, 16)  # a corridor that does not connect is grown by these, in turn


def cost_aware_path(planner, problem, cost: np.ndarray, penalty: float,
                    stop=None) -> tuple[SearchResult, int | None]:
    """The cheapest path for ``problem`` (its free mask, start and goal pixels) on ``cost``, and
    where it was found: inside the corridor ``planner``'s proposer (when it has one: cprpn,
    cprpn-rrtstar) proposes on the free mask (0), else inside that corridor grown by each of
    :data:`CORRIDOR_DILATIONS_PX` (the px it took: the network's corridor hugs the shortest path,
    and the ends may lie just outside it), else on the whole map (None; an exact planner such as
    astar proposes nothing and searches there at once). ``stop`` (a clocked stop condition)
    bounds the proposal and the search: ``stopped`` when its deadline or cancel flag fired. The
    path's ends are the problem's points."""
    from cprpn.maps.grid import inflate_mask

    deadline = getattr(stop, "deadline", None)
    expired = deadline.expired if deadline is not None else None
    free, region = problem.free, None
    proposer = getattr(planner, "proposer", None)
    if proposer is not None:
        try:
            proposal = proposer.propose(problem, stop)
        except Interrupted:
            return SearchResult(False, stopped=True), None
        if proposal is not None and proposal.region.any():  # None: no corridor fits in the time left
            region = proposal.region.copy()
            for point in (problem.start, problem.goal):  # the cells the ends touch stay in it
                rows, cols = point_pixels(point)
                region[np.ix_(sorted(rows), sorted(cols))] = True
    attempts: list[tuple[int | None, Callable[[], np.ndarray]]] = []
    if region is not None:
        attempts.append((0, lambda: free & region))
        attempts += [(d, lambda d=d: free & inflate_mask(region, d)) for d in CORRIDOR_DILATIONS_PX]
    attempts.append((None, lambda: free))
    found, where = SearchResult(False), None
    for where, mask in attempts:
        if expired is not None and expired():
            return SearchResult(False, stopped=True), None
        found = cost_astar(mask(), cost, problem.start, problem.goal, penalty=penalty,
                           should_stop=expired)
        if found.found or found.stopped:
            break
    if found.found:
        found.path = found.path.copy()
        found.path[0], found.path[-1] = problem.start, problem.goal
    return found, where if found.found else None


def cost_aware_plan(planner, problem, cost: np.ndarray, penalty: float, stop=None):
    """:func:`cost_aware_path` as a :class:`~cprpn.planning.base.PlanResult` (status ok,
    no_path or timeout, ``timings["total"]``), so the CLI, the HTTP service and the Nav2 server
    report it as any other plan. For a corridor planner ``rung`` says where the path was found,
    as the region planner's ladder numbers it: 0 inside the corridor, 1 inside it grown by
    ``info["dilation_px"]``, 3 on the whole map. ``stop`` is clocked here when it is not
    running yet."""
    import time

    from cprpn.planning.base import NO_PATH, OK, REASON_KEY, TIMEOUT, PlanResult
    from cprpn.planning.stop import start_clock

    t0 = time.perf_counter()
    stop = start_clock(stop, t0)
    found, where = cost_aware_path(planner, problem, cost, penalty, stop)
    info: dict = {"cost_penalty": float(penalty), "expanded": found.expanded}
    rung = None
    if getattr(planner, "proposer", None) is not None and found.found:
        rung = 3 if where is None else 0 if where == 0 else 1
        if where:
            info["dilation_px"] = where
    name = getattr(planner, "name", "")
    timings = {"total": time.perf_counter() - t0}
    if found.found:
        return PlanResult(OK, found.path, name, rung=rung, timings=timings, info=info)
    if found.stopped:
        info[REASON_KEY] = "the stop condition fired (time limit or cancel) before a path was found"
        return PlanResult(TIMEOUT, planner=name, timings=timings, info=info)
    info[REASON_KEY] = "start and goal are not connected"
    return PlanResult(NO_PATH, planner=name, timings=timings, info=info)


def _pieces(path_px, step: float) -> np.ndarray:
    """(M, 2) points of the polyline ``path_px`` with its corners kept and every segment cut
    into ceil(length / step) equal pieces."""
    p = np.asarray(path_px, dtype=float).reshape(-1, 2)
    if len(p) < 2:
        return p.copy()
    seg = np.diff(p, axis=0)
    n = np.maximum(1, np.ceil(np.hypot(seg[:, 0], seg[:, 1]) / step - 1e-9)).astype(np.int64)
    idx = np.repeat(np.arange(len(seg)), n)
    t = np.arange(len(idx)) - np.repeat(np.cumsum(n) - n, n)  # 0..n-1 within each segment
    return np.vstack([p[idx] + seg[idx] * (t / n[idx])[:, None], p[-1:]])


def _cells(points: np.ndarray, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """(rows, cols) of the cells under (x, y) pixel points (pixel centres are integers)."""
    cells = np.rint(points).astype(np.int64)
    h, w = shape
    return cells[:, 1].clip(0, h - 1), cells[:, 0].clip(0, w - 1)


def _length_and_cost(cost: np.ndarray, path_px) -> tuple[float, float]:
    """(length, cell cost along the path) in px of a polyline: segments cut to at most one
    diagonal step, each piece weighed by the mean cell cost at its ends."""
    pts = _pieces(path_px, SQRT2)
    if len(pts) < 2:
        return 0.0, 0.0
    rows, cols = _cells(pts, cost.shape)
    c = np.asarray(cost, dtype=np.float64)[rows, cols]
    d = np.hypot(*np.diff(pts, axis=0).T)
    return float(d.sum()), float(np.sum(d * 0.5 * (c[:-1] + c[1:])))


def cost_length(cost: np.ndarray, path_px, penalty: float) -> float:
    """The cost-weighted length (px) of any polyline, as :func:`cost_astar` weighs a move: each
    piece (segments cut to at most one diagonal step) costs its length x (1 + penalty x the mean
    cell cost at its ends). A path of 8-connected cells costs what cost_astar found; with
    ``penalty`` 0 it is the plain length. Why: a binary plan and a cost-aware one are then
    compared on one scale."""
    length, along = _length_and_cost(cost, path_px)
    return length + float(penalty) * along


def path_report(costmap: Costmap, path_px, penalty: float, distance: np.ndarray | None = None,
                cost: np.ndarray | None = None) -> dict:
    """What a plan on a costmap reports beside its length: ``cost_penalty``; ``cell_cost_px``,
    the cell cost summed along the path (cost in [0, 1] x px: 0 on free cells, whatever the
    penalty, so two plans compare on it); ``cost_length_px`` = length + penalty x cell_cost_px
    (:func:`cost_length`, what the cost-aware search minimises); and the clearance (distance to
    the nearest lethal cell, :func:`path_clearance`) ``clearance_min_px`` /
    ``clearance_median_px``; each also in metres (``_m``). ``distance``
    (:meth:`Costmap.lethal_distance`) and ``cost`` (:meth:`Costmap.cell_cost`): pass them when
    already computed (whole-map work)."""
    dist = costmap.lethal_distance() if distance is None else distance
    clear = path_clearance(dist, path_px)
    lo, mid = (float(clear.min()), float(np.median(clear))) if len(clear) else (float("nan"),) * 2
    length, along = _length_and_cost(costmap.cell_cost() if cost is None else cost, path_px)
    weighed = length + float(penalty) * along
    r = costmap.resolution
    return {"cost_penalty": float(penalty), "cell_cost_px": along, "cell_cost_m": along * r,
            "cost_length_px": weighed, "cost_length_m": weighed * r,
            "clearance_min_px": lo, "clearance_median_px": mid,
            "clearance_min_m": lo * r, "clearance_median_m": mid * r}


def path_clearance(distance: np.ndarray, path_px) -> np.ndarray:
    """Distance (px) to the nearest lethal cell at the cells along the polyline ``path_px``: its
    corners (a grid path: every cell it visits) and, on a longer segment, a cell every <= 1.41 px;
    read from :func:`lethal_distance`'s field."""
    return distance[_cells(_pieces(path_px, SQRT2), distance.shape)]
