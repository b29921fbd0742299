"""The HTTP planning service: a FastAPI app factory (``create_app``) and the viewer's routes.

Why this shape: planning is CPU work, so every request that plans, decodes an upload or renders a
map runs in a thread pool sized to the cores, never on the event loop; a gate admits a bounded
number of such jobs and answers the rest with 503 + Retry-After, so an overloaded service stays
responsive (``/healthz`` answers at once) instead of queueing without bound. Every bad input is a
4xx with ``{"error": "..."}``: 422 for every bad field (types are strict: ``true`` or ``"1"`` is
not a coordinate), 400 for a bad or truncated file, 404 for an unknown map, 413 for too much.
The planners' answers are the JSON ``cprpn plan --out`` writes. The field checks are the CLI's
own functions (``check_robot_radius``, ``check_threshold``, ``check_threshold_range``), so a
value is refused with the same bound and words everywhere.

The request path is kept to a few milliseconds beyond the planner (``benchmarks/http_overhead.py``):
maps are inflated once per radius, the report is made JSON-ready once, and one request of each
warm planner runs through the whole app before the server listens, so the first client does not
pay for compilation and imports.
"""
from __future__ import annotations

import asyncio
import base64
import io
import json
import logging
import os
import threading
from collections import OrderedDict
from concurrent.futures import Future, ThreadPoolExecutor
from contextlib import asynccontextmanager
from importlib.resources import files as package_files
from pathlib import Path
from collections.abc import Callable
from typing import Annotated, Literal

import numpy as np
from fastapi import FastAPI, File, Form, HTTPException, Request, UploadFile
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse, Response
from fastapi.staticfiles import StaticFiles
from PIL import Image
from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, StrictBool, StrictFloat, StrictStr
from pydantic_core import PydanticCustomError
from starlette.exceptions import HTTPException as StarletteHTTPException

try:  # optional: encodes a plan's JSON ten times faster (json_bytes)
    import orjson
except ImportError:
    orjson = None

from cprpn.planning.base import json_array, strict_json  # the one JSON rule, as `cprpn plan --out`
from cprpn.errors import ConfigError, CprpnError, InvalidPointError, MapFormatError
from cprpn.kinematics.robot import DEFAULT_FOOTPRINT_M, DEFAULT_TURNING_RADIUS_M
from cprpn.maps.grid import ROBOT_RADIUS_M, OccupancyGrid, check_robot_radius
from cprpn.maps.io import map_picture
from cprpn.planning.api import default_planner, metre_points, plan_report
from cprpn.planning.problem import Problem
from cprpn.planning.region_rule import THRESHOLD_RANGE_TEXT, check_threshold, check_threshold_range
from cprpn.planning.registry import capabilities, get_planner, planner_names, planners_with
from cprpn.planning.service import PlannerCache
from cprpn.planning.smooth import DENSE_STEP_PX, densify
from cprpn.planning.stop import time_limit
from cprpn.search.astar import check_heuristic_weight
from cprpn.search.costmap import check_cost_penalty, cost_aware_plan, path_report, warm_up_cost_search
from cprpn.serve.limits import MAX_ROBOT_RADIUS_M, LimitExceeded, Limits
from cprpn.planning.batching import DEFAULT_MAX_BATCH
from cprpn.serve.mapdir import DEFAULT_STORE_BYTES, MapDirectory
from cprpn.serve.store import MapStore, ReadOnlyMap, StoredCostmap, UnknownCostmap, UnknownMap

log = logging.getLogger(__name__)

API_VERSION = "1"
WEB_DIR = Path(str(package_files("cprpn") / "web"))
PLANNER_VARIANTS_KEPT = 16  # planners built for a request's threshold / heuristic weight, reused
WARM_PLANNERS = ("astar",)  # warmed at start-up besides the default planner: the exact reference


def _cprpn_check(check, name: str, what: str | None = None):
    """A before-validator running one of cprpn's own checks, its ConfigError as the field's
    message. With ``what``, a bool or a string is refused first, as ``what`` (check_threshold
    takes ``float("0.5")``; check_robot_radius refuses both itself)."""
    def validate(value):
        if value is None:
            return value
        try:
            if what is not None and (isinstance(value, bool) or
                                     not isinstance(value, (int, float, list, tuple))):
                raise ConfigError(f"{name} must be {what}, got {value!r}")
            return check(value, name)
        except ConfigError as e:
            raise PydanticCustomError("cprpn_check", "{reason}", {"reason": str(e)}) from None
    return BeforeValidator(validate)


def _check_range(value, name: str) -> tuple[float, float]:
    """Two JSON numbers (a bool or a string is refused), then check_threshold_range."""
    if not isinstance(value, (list, tuple)) or len(value) != 2 or \
            any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in value):
        raise ConfigError(f"{name} must be two numbers [lo, hi], got {value!r}")
    return check_threshold_range(value, name)


RobotRadius = Annotated[float, _cprpn_check(check_robot_radius, "robot_radius_m")]
Threshold = Annotated[float, _cprpn_check(check_threshold, "threshold",
                                          f"a number in {THRESHOLD_RANGE_TEXT}")]
ThresholdRange = Annotated[tuple[float, float], _cprpn_check(_check_range, "threshold_range")]
HeuristicWeight = Annotated[float, _cprpn_check(check_heuristic_weight, "heuristic_weight")]
CostPenalty = Annotated[float, _cprpn_check(lambda v, name: check_cost_penalty(v, name=name), "cost_penalty")]
Point = tuple[StrictFloat, StrictFloat]  # JSON numbers: 3 and 3.0 are, true and "3" are not
Pose = Annotated[list[StrictFloat], Field(min_length=2, max_length=3)]  # (x, y) or (x, y, θ)


class Busy(Exception):
    """The service is full or the request ran out of time: 503 with Retry-After."""


class PlanRequest(BaseModel):
    """One planning query (``POST /v1/plan``)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, json_schema_extra={
        "examples": [{"map_id": "ros-lse_arena", "start": [10, 10], "goal": [60, 45],
                      "units": "px", "planner": "astar"}]})

    map_id: StrictStr = Field(min_length=1, max_length=200, description="an id from GET /v1/maps")
    start: Pose = Field(description="(x, y): pixels (x = column, y = row) or metres; (x, y, θ) for a "
                                    "car or dubins robot, θ in radians in the map frame (CCW from +x, y up)")
    goal: Pose = Field(description="(x, y) or (x, y, θ), same units as start")
    units: Literal["px", "m"] = Field("px", description="px, or map metres (ROS origin convention)")
    robot_radius_m: RobotRadius = Field(ROBOT_RADIUS_M, ge=0, le=MAX_ROBOT_RADIUS_M,
                                        description="obstacles are inflated by this radius (m)")
    planner: Literal[tuple(planner_names())] | None = Field(  # type: ignore[valid-type]
        None, description="planner name; default: the learned planner when its weights ship")
    time_limit: StrictFloat | None = Field(None, gt=0, description="seconds the planner may take, "
                                           "as `cprpn plan --time-limit` (default: the planner's "
                                           "own stop condition); at most the service's request "
                                           "timeout")
    threshold: Threshold | None = Field(None, ge=0, le=1, description=(
        "fixed corridor cut-off in [0, 1] for planner cprpn, as `cprpn plan --threshold` "
        "(default: the rule stored with the weights)"))
    threshold_range: ThresholdRange | None = Field(None, description=(
        "[lo, hi], 0 < lo <= hi < 1: the connecting threshold for planner cprpn, as `cprpn plan "
        "--threshold-range`"))
    heuristic_weight: HeuristicWeight | None = Field(None, description=(
        "weighted search for the planners that take one (GET /v1/planners: weighted_planners), as "
        "`cprpn plan --heuristic-weight`: W >= 1 trades length for speed (length <= W x the planner's optimum; "
        "default 1)"))
    robot: Literal["holonomic", "car", "dubins"] = Field("holonomic", description=(
        "motion model: holonomic (a point on the map inflated by robot_radius_m), car (Reeds–Shepp) "
        "or dubins (forward only); car and dubins plan poses with planner hybrid-astar or "
        "cprpn-hybrid and return poses_px / poses_m [x, y, θ, direction]"))
    turning_radius_m: StrictFloat | None = Field(None, gt=0, description=(
        "minimum turning radius of a car or dubins robot in metres (default 0.5)"))
    footprint_m: list[StrictFloat] | None = Field(None, min_length=2, max_length=3, description=(
        "[length, width] or [length, width, offset] in metres: an oriented rectangle for a car or "
        "dubins robot (offset: how far its centre lies ahead of the pose); without one the robot is "
        "a disk of robot_radius_m and the map is not inflated"))
    costmap_id: StrictStr | None = Field(None, min_length=1, max_length=200, description=(
        "plan on a Nav2 costmap of map_id (an id from POST /v1/costmaps), as `cprpn plan --costmap`: "
        "its lethal, inscribed and unknown cells are blocked, and the map is not inflated unless "
        "robot_radius_m is given; the answer's costmap field holds the path's cost-weighted "
        "length and clearance"))
    cost_penalty: CostPenalty | None = Field(None, description=(
        "with costmap_id: weigh cell cost as Smac's cost_penalty, as `cprpn plan --cost-penalty` "
        "(a move costs its length x (1 + W x mean cell cost / 98); W > 0 for planner astar, auto, "
        "cprpn, cprpn-rrtstar; default 0: plan on the blocked cells alone)"))
    layers: StrictBool = Field(True, description="include the region and probability as PNG images")
    dense: StrictBool = Field(False, description=(
        "also return the path with points at most one map cell apart (path_dense_px, "
        "path_dense_m), as the ROS node answers"))


def _field_error(field: str, message: str) -> RequestValidationError:
    """A 422 for one field, in the shape pydantic's own errors take (see the handler)."""
    return RequestValidationError([{"type": "value_error", "loc": ("body", field), "msg": message,
                                    "input": None}])


class _Gate:
    """A counter of admitted jobs; thread-safe because jobs end on worker threads."""

    def __init__(self, size: int) -> None:
        self.size = size
        self._used = 0
        self._lock = threading.Lock()

    def try_acquire(self) -> bool:
        with self._lock:
            if self._used >= self.size:
                return False
            self._used += 1
            return True

    def release(self, *_: object) -> None:
        with self._lock:
            self._used -= 1

    @property
    def in_use(self) -> int:
        return self._used


class PlanningService:
    """The state behind the routes: maps, planners, the worker pool and its gate."""

    def __init__(self, limits: Limits, maps_dir: Path | None, store: MapDirectory | None = None,
                 batching: tuple | None = None) -> None:
        self.limits = limits
        self.store = MapStore(limits, store)
        self.shared_ids = self.store.add_shared(maps_dir)
        self.planners = PlannerCache(batching)
        self.default_planner = default_planner()
        self.default_kinematic_planner = default_planner(kinematic=True)
        self._executor: ThreadPoolExecutor | None = None
        self._executor_lock = threading.Lock()
        self.gate = _Gate(limits.pending)
        self._variants: OrderedDict[tuple, object] = OrderedDict()
        self._variants_lock = threading.Lock()

    def executor(self) -> ThreadPoolExecutor:
        """The worker pool, made on first use (and again after a lifespan shutdown: test
        clients run one lifespan per client)."""
        with self._executor_lock:
            if self._executor is None:
                self._executor = ThreadPoolExecutor(max_workers=self.limits.workers,
                                                    thread_name_prefix="cprpn-plan")
            return self._executor

    def shutdown(self) -> None:
        """Stop the worker pool: queued jobs are cancelled, running ones finish."""
        with self._executor_lock:
            ex, self._executor = self._executor, None
        if ex is not None:
            ex.shutdown(wait=False, cancel_futures=True)

    async def offload(self, fn, *args):
        """Run ``fn(*args)`` on the worker pool within the request timeout; Busy when the gate is
        full or time runs out. The gate slot is held until the job really ends (a timed-out job
        still occupies its worker), so the bound is on work, not on waiting clients."""
        if not self.gate.try_acquire():
            raise Busy(f"the service is busy ({self.gate.size} requests in progress)")
        try:
            cf: Future = self.executor().submit(fn, *args)
        except RuntimeError:  # shutting down
            self.gate.release()
            raise Busy("the service is shutting down") from None
        cf.add_done_callback(self.gate.release)
        try:
            return await asyncio.wait_for(asyncio.wrap_future(cf), self.limits.request_timeout_s)
        except asyncio.TimeoutError:
            cf.cancel()  # only succeeds while it still waits for a worker
            raise Busy(f"the request did not finish within {self.limits.request_timeout_s:g} s") \
                from None
        except asyncio.CancelledError:  # the server stops (cprpn serve's graceful timeout)
            cf.cancel()
            raise Busy("the service is stopping") from None

    # ------------------------------------------------------------------ jobs (worker threads)
    def check_request(self, req: PlanRequest) -> None:
        """The field rules that need the service: RequestValidationError (422) when broken."""
        timeout = self.limits.request_timeout_s
        if req.time_limit is not None and req.time_limit > timeout:
            raise _field_error("time_limit", f"time_limit must be at most the service's request "
                                             f"timeout, {timeout:g} s; got {req.time_limit:g}")
        name = self.planner_name(req)
        can = capabilities(name)
        for field in ("threshold", "threshold_range"):
            if getattr(req, field) is not None and not can.region_rule:
                raise _field_error(field, f"{field} applies to planner "
                                          f"{' or '.join(planners_with('region_rule'))} only, not {name}")
        if req.threshold is not None and req.threshold_range is not None:
            raise _field_error("threshold_range", "give threshold or threshold_range, not both")
        if req.heuristic_weight is not None and not can.weighted:
            raise _field_error("heuristic_weight", f"heuristic_weight applies to planner "
                                                   f"{', '.join(planners_with('weighted'))} only, not {name}")
        if req.cost_penalty is not None:
            if req.costmap_id is None:
                raise _field_error("cost_penalty", "cost_penalty weighs the cells of a costmap: give "
                                                   "costmap_id (POST /v1/costmaps)")
            try:
                check_cost_penalty(req.cost_penalty, name, kinematic=req.robot != "holonomic")
            except ConfigError as e:
                raise _field_error("cost_penalty", str(e)) from None
            if req.cost_penalty > 0 and req.heuristic_weight is not None:
                raise _field_error("heuristic_weight", "cost_penalty plans its own cost-weighted "
                                                       "search: heuristic_weight would not apply")
        self.robot_of(req)  # the robot fields agree (422 before any work)

    def costmap_of(self, req: PlanRequest) -> StoredCostmap | None:
        """The request's costmap (None without costmap_id): UnknownCostmap (404) when there is
        none with that id, 422 when it was uploaded for another map."""
        if req.costmap_id is None:
            return None
        c = self.store.get_costmap(req.costmap_id)
        if c.map_id != req.map_id:
            raise _field_error("costmap_id", f"costmap {req.costmap_id} was uploaded for map "
                                             f"{c.map_id}, not {req.map_id}")
        return c

    def robot_of(self, req: PlanRequest):
        """The request's robot (None: a point robot), its fields checked together: 422 naming the
        field when they disagree (a heading for a point robot, a footprint for a holonomic one)."""
        from cprpn.kinematics.robot import robot_from_options

        name = self.planner_name(req)
        kinematic = capabilities(name).kinematic
        if req.robot == "holonomic":
            for field in ("turning_radius_m", "footprint_m"):
                if getattr(req, field) is not None:
                    raise _field_error(field, f"{field} applies to a car or dubins robot (robot)")
            for field in ("start", "goal"):
                if len(getattr(req, field)) == 3:
                    raise _field_error(field, f"a {field} heading needs robot car or dubins")
            if kinematic:
                raise _field_error("planner", f"planner {name} plans for a car or dubins robot (robot)")
            return None
        for field in ("start", "goal"):
            if len(getattr(req, field)) != 3:
                raise _field_error(field, f"a {req.robot} robot needs {field} as (x, y, theta)")
        if not kinematic:
            raise _field_error("planner", f"planner {name} plans for a point robot; a {req.robot} robot "
                                          f"needs hybrid-astar or cprpn-hybrid")
        try:
            return robot_from_options(req.robot, req.turning_radius_m,
                                      tuple(req.footprint_m) if req.footprint_m is not None else None,
                                      req.robot_radius_m)
        except ConfigError as e:
            raise _field_error("footprint_m" if req.footprint_m is not None else "robot_radius_m", str(e)) from None

    def planner_name(self, req: PlanRequest) -> str:
        """The request's planner, else the default for its robot (point, or car / dubins)."""
        return req.planner or (self.default_kinematic_planner if req.robot != "holonomic" else self.default_planner)

    def planner_for(self, req: PlanRequest):
        """The cached planner, or for a threshold or heuristic weight one built with it (sharing
        the cached planner's network: a planner per value would load the network once per value
        a client sends), kept for the next PLANNER_VARIANTS_KEPT such requests so that repeated
        values do not warm a new planner up each time."""
        name = self.planner_name(req)
        planner = self.planners.get(name)
        options = {k: v for k, v in (("threshold", req.threshold), ("threshold_range", req.threshold_range),
                                     ("heuristic_weight", req.heuristic_weight)) if v is not None}
        if not options:
            return planner
        key = (name, tuple(sorted(options.items())))
        with self._variants_lock:
            variant = self._variants.get(key)
            if variant is not None:
                self._variants.move_to_end(key)
                return variant
        if capabilities(name).region_rule:
            options["predictor"] = planner.predictor
        variant = get_planner(name, **options)
        with self._variants_lock:
            self._variants[key] = variant
            while len(self._variants) > PLANNER_VARIANTS_KEPT:
                self._variants.popitem(last=False)
        return variant

    def plan_job(self, req: PlanRequest) -> dict:
        robot = self.robot_of(req)
        costmap = self.costmap_of(req)
        if costmap is not None:
            # the inscribed cells are the robot's radius: inflated only by a radius given; a car
            # checks its footprint against the lethal cells (the inscribed ones would inflate it twice)
            given = "robot_radius_m" in req.model_fields_set
            radius = req.robot_radius_m if given and robot is None else 0.0
            grid = self.store.costmap_grid(costmap.id, robot is None, radius)
            return self.plan_on(grid, req, robot, costmap, radius)
        # a car or dubins robot carries its footprint: the map is not inflated again
        grid = self.store.inflated(req.map_id, 0.0 if robot is not None else req.robot_radius_m)
        return self.plan_on(grid, req, robot)

    def plan_on(self, grid, req: PlanRequest, robot=None, costmap: StoredCostmap | None = None,
                radius_m: float | None = None) -> dict:
        """The answer to ``req`` on ``grid`` (inflated as the request says): JSON-ready, as
        ``plan_report`` makes it plus the service's fields (each JSON-ready as added: the
        report is not walked twice). With ``costmap``: cost-aware when ``req.cost_penalty`` > 0
        (:func:`cprpn.search.costmap.cost_aware_plan`), and the answer's ``costmap`` holds the
        path's cost-weighted length and clearance (:func:`cprpn.search.costmap.path_report`);
        ``radius_m``: the inflation used, when not the request's."""
        start, goal = req.start, req.goal
        if req.units == "m":
            start, goal = metre_points(grid, start, goal)
        problem = Problem(grid, start, goal, robot=robot)  # InvalidPointError -> 422
        planner = self.planner_for(req)
        stop = time_limit(req.time_limit) if req.time_limit is not None else None
        penalty = req.cost_penalty or 0.0
        if costmap is not None and penalty > 0:
            result = cost_aware_plan(planner, problem, costmap.cost, penalty, stop)
        else:
            result = planner.solve(problem, stop)
        if robot is not None and str(result.status) == "invalid_input":  # e.g. a colliding pose
            raise _field_error("start", result.info.get("reason") or "the planner refused this query")
        ends = (problem.start_pose, problem.goal_pose) if robot is not None else (problem.start, problem.goal)
        report = plan_report(grid, result, *ends, robot=robot)
        radius = float(req.robot_radius_m if radius_m is None else radius_m)
        report.update(map_id=req.map_id, robot_radius_m=radius, units=req.units)
        if costmap is not None:
            costs = path_report(costmap.costmap, result.path, penalty, costmap.distance, costmap.cost) \
                if result.success else {"cost_penalty": penalty}
            report["costmap"] = strict_json({"id": costmap.id, **costs})
        if req.dense:
            dense = densify(result.path, DENSE_STEP_PX) if result.success else np.zeros((0, 2))
            report.update(path_dense_px=json_array(dense),
                          path_dense_m=json_array(grid.pixel_to_world(dense)) if len(dense) else [])
        report.update(_layers(result.proposal, grid.free) if req.layers else
                      {"region": None, "probability": None})
        return report

    def plan_body(self, req: PlanRequest) -> bytes:
        """:meth:`plan_job`'s answer as JSON, encoded here on the worker thread: never on the
        event loop, which stays free for other requests."""
        return json_bytes(self.plan_job(req))

    def upload_job(self, files: list[tuple[str, bytes]]) -> dict:
        return self.store.add_upload(files).info()

    def costmap_job(self, map_id: str, files: list[tuple[str, bytes]]) -> dict:
        return self.store.add_costmap(map_id, files).info()

    def image_job(self, map_id: str) -> bytes:
        return _png(map_picture(self.store.get(map_id).grid))

    def warm(self) -> None:
        """Build the default planner (the learned one loads its network) and WARM_PLANNERS now,
        and answer one small request with each (kernels compile or load, the report's and the
        pictures' imports load), so that the first client's request costs what any other does."""
        free = np.ones((24, 24), dtype=bool)
        free[4:20, 11:13] = False  # a wall: every stage of a planner runs
        grid = OccupancyGrid(~free, 0.05, (0.0, 0.0), {})
        for name in dict.fromkeys((self.default_planner, *WARM_PLANNERS)):
            try:
                self.plan_on(grid, PlanRequest(map_id="warm-up", start=[3.0, 12.0], goal=[20.0, 12.0],
                                               planner=name, layers=True, dense=True))
            except CprpnError as e:  # serve anyway: its first request pays, and says what is wrong
                log.warning("warm-up of planner %s failed: %s", name, e)
        warm_up_cost_search()  # the cost-aware search's kernel (cost_penalty)


def json_bytes(obj) -> bytes:
    """``obj`` (JSON-ready: :func:`strict_json`) as compact JSON, by orjson when it is installed:
    a 700-point plan is 25 kB of floats, 2 ms for the standard encoder, 0.2 ms for orjson (the
    same numbers when parsed)."""
    if orjson is not None:
        return orjson.dumps(obj)
    return json.dumps(obj, ensure_ascii=False, allow_nan=False, separators=(",", ":")).encode()


def _png(a: np.ndarray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(a).save(buf, format="PNG")
    return buf.getvalue()


def _b64png(a: np.ndarray) -> str:
    return base64.b64encode(_png(a)).decode("ascii")


def _layers(proposal, free: np.ndarray) -> dict:
    """Region (255 inside) and probability (0..255) as base64 PNGs the viewer draws. The region
    is the proposed one on free cells: what the planner searched and the report's ``region_px``
    counts (the proposal also covers obstacle cells, 43 of 1104 on the README's tb3 query)."""
    if proposal is None:  # a full-map planner, or the fast path
        return {"region": None, "probability": None}
    region = {"png": _b64png(np.where(proposal.region & free, 255, 0).astype(np.uint8))}
    p = proposal.prob_on_map()
    prob = None if p is None else {"png": _b64png(np.clip(np.rint(p * 255), 0, 255).astype(np.uint8))}
    return {"region": region, "probability": prob}


def _hex(colour) -> str:
    """A matplotlib colour of cprpn.viz ("#rrggbb" or an (r, g, b) tuple in [0, 1]) as "#rrggbb"."""
    if isinstance(colour, str):
        return colour.lower()
    return "#" + "".join(f"{round(255 * float(c)):02x}" for c in colour[:3])


def viewer_style() -> dict:
    """The CLI pictures' colours (cprpn.viz), so the viewer draws a map as ``cprpn plan --png``
    does: its one source, read here rather than copied into the JavaScript."""
    from cprpn import viz

    return {"obstacle": _hex(viz.OBSTACLE_RGB), "free": _hex(viz.FREE_RGB),
            "probability": _hex(viz.PROB_RGB), "probability_alpha": viz.PROB_ALPHA,
            "region": _hex(viz.REGION_RGB), "region_alpha": viz.REGION_ALPHA,
            "region_edge": _hex(viz.REGION_EDGE_RGB),
            "paths": [_hex(c) for c in viz.PATH_COLOURS],
            "start": _hex(viz.START_RGB), "goal": _hex(viz.GOAL_RGB),
            "footprint": _hex(viz.FOOTPRINT_RGB), "cusp": _hex(viz.CUSP_RGB)}


def _error(status: int, message: str, headers: dict | None = None) -> JSONResponse:
    return JSONResponse({"error": message}, status_code=status, headers=headers)


class BodyLimit:
    """Refuse request bodies over ``max_bytes`` with 413 before they are parsed or spooled (by
    Content-Length when given, else by counting the chunks as they arrive), and a multipart body
    that ends before its closing boundary with 400: the form parser would silently drop the cut
    part, and the client would hear "files: Field required" for a file it did send."""

    def __init__(self, app, max_bytes: int) -> None:
        self.app = app
        self.max_bytes = max_bytes

    async def __call__(self, scope, receive, send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        too_big = f"request body over the limit of {self.max_bytes} bytes"
        headers = dict(scope.get("headers") or [])
        length = headers.get(b"content-length")
        if length is not None:
            try:
                n = int(length)
            except ValueError:
                await _error(400, "bad Content-Length header")(scope, receive, send)
                return
            if n > self.max_bytes:
                await _error(413, too_big)(scope, receive, send)
                return
        closing = _multipart_closing(headers.get(b"content-type", b""))
        seen, tail, closed = 0, b"", closing is None

        async def counted():
            nonlocal seen, tail, closed
            message = await receive()
            if message["type"] == "http.request":
                body = message.get("body", b"")
                seen += len(body)
                if seen > self.max_bytes:  # fastapi's HTTPException: the body parser re-raises it
                    raise HTTPException(413, too_big)
                if not closed:
                    window = tail + body
                    closed = closing in window
                    tail = window[-len(closing):]
                    if not closed and not message.get("more_body", False):
                        raise HTTPException(400, f"truncated multipart upload: the body ends "
                                                 f"after {seen} bytes without the closing "
                                                 f"boundary; send the whole file again")
            return message

        await self.app(scope, counted, send)


def _multipart_closing(content_type: bytes) -> bytes | None:
    """The close delimiter (``--boundary--``) of a multipart body, None for other bodies (and
    for a multipart type without a boundary, which the form parser refuses itself)."""
    kind, _, params = content_type.decode("latin-1").partition(";")
    if kind.strip().lower() != "multipart/form-data":
        return None
    for param in params.split(";"):
        key, _, value = param.strip().partition("=")
        if key.strip().lower() == "boundary" and value.strip().strip('"'):
            return b"--" + value.strip().strip('"').encode("latin-1") + b"--"
    return None


def create_app(limits: Limits | None = None, maps_dir: str | Path | None = "shared",
               warm: bool = False, store_dir: str | Path | None = None,
               store_bytes: int = DEFAULT_STORE_BYTES, batch_window_s: float = 0.0,
               max_batch: int = DEFAULT_MAX_BATCH, batcher: Callable | None = None) -> FastAPI:
    """The service. ``maps_dir``: "shared" preloads ``cprpn.bench.suites.default_maps_dir()``,
    a folder preloads that one, None preloads nothing. ``warm`` builds the default planner now.
    ``store_dir``: the folder uploads persist in (:class:`cprpn.serve.mapdir.MapDirectory`, at
    most ``store_bytes``; shared by every process given it); None keeps them in memory only.
    ``batch_window_s`` > 0 batches concurrent requests' network forwards (at most ``max_batch``;
    :mod:`cprpn.planning.batching`; ``batcher(run, window_s, max_batch)`` makes what groups them, by default
    ``ForwardBatcher``, Ray Serve's in a Ray deployment); the answer's ``info.batch`` says how."""
    limits = limits or Limits()
    if maps_dir == "shared":
        from cprpn.bench.suites import default_maps_dir
        maps_dir = default_maps_dir()
    store = MapDirectory(store_dir, store_bytes) if store_dir is not None else None
    batching = (batch_window_s, max_batch, batcher) if batch_window_s > 0 else None
    svc = PlanningService(limits, Path(maps_dir) if maps_dir is not None else None, store, batching)
    if warm:
        svc.warm()
    # what GET /v1/planners lists, asked of the registry once (it imports every planner's module)
    listed = {"threshold_planners": planners_with("region_rule"), "weighted_planners": planners_with("weighted"),
              "kinematic_planners": planners_with("kinematic")}

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        yield
        svc.shutdown()

    # no /docs or /redoc: FastAPI's pages load their scripts from a CDN; the schema is enough
    app = FastAPI(title="cprpn planning service", version=API_VERSION, lifespan=lifespan,
                  docs_url=None, redoc_url=None,
                  description="Plan robot paths with CP-RPN and the reference planners. Points "
                              "are (x, y) pixels (x = column, y = row) unless units = m.")
    app.state.service = svc
    app.add_middleware(BodyLimit, max_bytes=limits.max_upload_bytes)
    _install_error_handlers(app, limits)

    @app.get("/", include_in_schema=False)
    async def index() -> FileResponse:
        return FileResponse(WEB_DIR / "index.html", media_type="text/html")

    app.mount("/web", StaticFiles(directory=WEB_DIR), name="web")

    @app.get("/healthz", summary="liveness and load")
    async def healthz() -> dict:
        return {"status": "ok", "workers": limits.workers, "in_progress": svc.gate.in_use,
                "capacity": svc.gate.size, "maps": len(svc.store.list()), "pid": os.getpid()}

    @app.get("/v1/planners", summary="planner names, the default and the request defaults")
    async def planners() -> dict:
        return {"planners": planner_names(), "default": svc.default_planner,
                "defaults": {"robot_radius_m": ROBOT_RADIUS_M, "time_limit": None, "units": "px",
                             "threshold": None, "threshold_range": None, "heuristic_weight": None,
                             "dense": False},
                **{key: list(names) for key, names in listed.items()},
                "default_kinematic": svc.default_kinematic_planner,
                "robot_defaults": {"turning_radius_m": DEFAULT_TURNING_RADIUS_M,
                                   "footprint_m": list(DEFAULT_FOOTPRINT_M)},
                "limits": {"max_upload_bytes": limits.max_upload_bytes,
                           "max_map_pixels": limits.max_map_pixels,
                           "request_timeout_s": limits.request_timeout_s}}

    @app.get("/v1/style", summary="the colours of the CLI pictures, for the viewer")
    async def style() -> dict:
        return {"colours": viewer_style()}

    @app.get("/v1/maps", summary="the maps this service plans on")
    async def list_maps() -> dict:
        return {"maps": svc.store.list()}

    @app.post("/v1/maps", status_code=201, summary="upload a map",
              description="One file (.png/.pgm/.jpg/.bmp image, Moving AI .map, .npy) or a ROS "
                          "map_server .yaml plus the image it names, as multipart 'files'.")
    async def upload_map(files: Annotated[list[UploadFile], File(description="the map file(s)")]
                         ) -> dict:
        data = [(f.filename or "", await f.read()) for f in files]
        return await svc.offload(svc.upload_job, data)

    @app.post("/v1/costmaps", status_code=201, summary="upload a Nav2 costmap for a map",
              description="For cost-aware planning (POST /v1/plan's costmap_id, cost_penalty): the "
                          "map's id as form field 'map_id' and, as multipart 'files', one .npy of "
                          "Nav2 costmap values -1..100 (100 lethal, 99 inscribed, 1-98 cost, 0 "
                          "free, -1 unknown; the map's size, row 0 the top) or what "
                          "`map_saver_cli --mode raw` writes (.yaml plus its image). The id is "
                          "the content's address; 400 for a bad file, 404 for an unknown map.")
    async def upload_costmap(map_id: Annotated[str, Form(description="the map it is a costmap of")],
                             files: Annotated[list[UploadFile], File(description="the costmap file(s)")]
                             ) -> dict:
        svc.store.get(map_id)  # 404 before queueing
        data = [(f.filename or "", await f.read()) for f in files]
        return await svc.offload(svc.costmap_job, map_id, data)

    @app.get("/v1/maps/{map_id}", summary="one map's size, resolution and origin")
    async def map_info(map_id: str) -> dict:
        return svc.store.get(map_id).info()

    @app.delete("/v1/maps/{map_id}", status_code=204, response_class=Response,
                summary="delete an uploaded map (from every process on the same store)")
    async def delete_map(map_id: str) -> Response:
        svc.store.delete(map_id)
        return Response(status_code=204)

    @app.get("/v1/maps/{map_id}/image.png", summary="the map as a picture",
             response_class=Response,
             responses={200: {"content": {"image/png": {}}}})
    async def map_image(map_id: str) -> Response:
        svc.store.get(map_id)  # 404 before queueing
        png = await svc.offload(svc.image_job, map_id)
        return Response(png, media_type="image/png", headers={"Cache-Control": "max-age=60"})

    @app.post("/v1/plan", summary="plan a path",
              description="The JSON `cprpn plan --out` writes (status, path in pixels and metres, "
                          "metrics, validation, per-stage timings, region_px: the pixels of the "
                          "region searched), plus map_id, units, the planner's region (on free "
                          "cells: region_px of them) and probability as base64 PNGs (null when it "
                          "has none), and with dense: true path_dense_px / path_dense_m (points "
                          "at most one cell apart). No path is 200 with status no_path (or "
                          "not_found, timeout); a bad field is 422.")
    async def plan(req: PlanRequest) -> Response:
        svc.check_request(req)  # 422
        svc.store.get(req.map_id)  # 404 before queueing (a costmap's 404 / 422: on the worker)
        return Response(await svc.offload(svc.plan_body, req), media_type="application/json")

    return app


def _install_error_handlers(app: FastAPI, limits: Limits) -> None:
    """Every failure as ``{"error": "..."}`` with a 4xx (or 503 + Retry-After when busy)."""

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        return _error(exc.status_code, str(exc.detail), getattr(exc, "headers", None))

    @app.exception_handler(RequestValidationError)
    async def invalid(request: Request, exc: RequestValidationError) -> JSONResponse:
        parts = []
        for e in exc.errors()[:5]:
            loc = ".".join(str(x) for x in e.get("loc", ()) if x != "body")
            msg = e.get("msg", "invalid")
            parts.append(f"{loc}: {msg}" if loc and not msg.startswith(loc) else msg)
        return _error(422, "; ".join(parts) or "invalid request")

    @app.exception_handler(UnknownMap)
    async def unknown_map(request: Request, exc: UnknownMap) -> JSONResponse:
        return _error(404, f"no map with id {exc.args[0]!r} (see GET /v1/maps)")

    @app.exception_handler(UnknownCostmap)
    async def unknown_costmap(request: Request, exc: UnknownCostmap) -> JSONResponse:
        return _error(404, f"no costmap with id {exc.args[0]!r} (upload one: POST /v1/costmaps)")

    @app.exception_handler(ReadOnlyMap)
    async def read_only(request: Request, exc: ReadOnlyMap) -> JSONResponse:
        return _error(403, str(exc))

    @app.exception_handler(InvalidPointError)
    async def bad_point(request: Request, exc: InvalidPointError) -> JSONResponse:
        return _error(422, str(exc))

    @app.exception_handler(LimitExceeded)
    async def too_large(request: Request, exc: LimitExceeded) -> JSONResponse:
        return _error(413, str(exc))

    @app.exception_handler(CprpnError)
    async def bad_input(request: Request, exc: CprpnError) -> JSONResponse:
        # a bad file is 400; anything else cprpn refuses is a bad field of the request: 422
        return _error(400 if isinstance(exc, MapFormatError) else 422, str(exc))

    @app.exception_handler(Exception)
    async def internal(request: Request, exc: Exception) -> JSONResponse:
        # a bug, not bad input: say so in the same JSON shape (the fuzz test fails on any 5xx)
        log.exception("internal error on %s %s", request.method, request.url.path)
        return _error(500, f"internal error: {type(exc).__name__}")

    @app.exception_handler(Busy)
    async def busy(request: Request, exc: Busy) -> JSONResponse:
        return _error(503, str(exc), {"Retry-After": str(limits.retry_after_s)})
