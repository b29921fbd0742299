"""cprpn as a Nav2 planner server: lifecycle node ``planner_server`` serving Nav2 Kilted's
``compute_path_to_pose`` and ``compute_path_through_poses`` actions.

Why a node of its own (not the GetPlan node): Nav2's behaviour tree and its Python commander
talk to a *lifecycle* node through two actions with their own error codes, pick a planner by
``planner_id`` from a parameters file, take the start from TF, and plan on the global costmap.
The action types are built by :mod:`cprpn.ros.interfaces` (no wheel ships them) and imported
after :func:`cprpn.ros.interfaces.activate`; this module imports them lazily for that reason.

Parameters (Nav2's names where Nav2 has one; a Nav2 ``planner_server`` YAML section works):
``planner_plugins`` (ids, default ``["GridBased"]``; the first is the default for an empty
``planner_id``); per id ``<id>.plugin`` (a cprpn planner name, or one of Nav2's plugin names in
:data:`NAV2_PLUGINS`) and the options of :class:`PlannerSpec`; ``global_frame`` (``map``),
``robot_base_frame`` (``base_link``), ``map_topic`` (``/map``), ``costmap_topic`` (empty: plan
on ``map_topic``; else a Nav2 costmap, 100 lethal, 99 inscribed, 1-98 cost, -1 unknown).

On a costmap, ``<id>.cost_penalty`` > 0 makes a request cost-aware through
:func:`cprpn.search.costmap.cost_aware_plan` (astar: the cost-weighted search on the whole map;
cprpn, cprpn-rrtstar: the corridor proposed on the lethal/inscribed mask, the same search inside
it, grown or the whole map when it does not connect); 0 plans on the mask alone. Every 2-D path passes
the independent validator on the grid it was planned on before it is sent, and its clearance
(and cost) is logged.

The map or costmap is converted (and inflated for every configured robot radius) once per
message, never per request. A request's time limit is its planner's ``max_planning_time``: one
deadline for the whole request (every leg of a through-poses request shares it). A cancel sets
the running plan's deadline flag, which the planners' kernels poll: it stops within
milliseconds.
"""
from __future__ import annotations

import math
import threading
import time
import traceback
from dataclasses import dataclass, field

import numpy as np
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import OccupancyGrid as OccupancyGridMsg
from nav_msgs.msg import Path as PathMsg
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from cprpn.errors import ConfigError, CprpnError, InvalidPointError
from cprpn.maps.grid import ROBOT_RADIUS_M, OccupancyGrid
from cprpn.planning.base import NO_PATH, NOT_FOUND, OK, TIMEOUT
from cprpn.planning.problem import Problem
from cprpn.planning.registry import capabilities, planner_names
from cprpn.planning.service import PlannerCache
from cprpn.planning.smooth import DENSE_STEP_PX, densify
from cprpn.planning.stop import start_clock, time_limit
from cprpn.planning.validate import validate_path
from cprpn.ros.convert import grid_from_msg, path_msg, pose_path_msg, yaw_of
from cprpn.ros.costmap import Costmap, costmap_from_msg
from cprpn.ros.node import LATCHED, check_parameter, robot_of
from cprpn.serve.signals import BusyCount
from cprpn.ros.tf import TfBuffer
from cprpn.search.costmap import (check_cost_penalty, cost_aware_plan, lethal_distance,
                                  path_clearance, path_report, warm_up_cost_search)

NODE_NAME = "planner_server"  # Nav2's: its lifecycle manager and parameters file name it
DEFAULT_PLANNER_ID = "GridBased"
DEFAULT_MAX_PLANNING_TIME_S = 5.0  # Smac's max_planning_time default
DEFAULT_COSTMAP_UPDATE_TIMEOUT_S = 1.0  # Nav2's: how long a request waits for a first map
FOOTPRINT_ON_COSTMAP = "lethal"  # the planning grid of a kinematic robot on a costmap
NO_LIMIT_S = 24 * 3600.0  # "no limit" still gets a finite deadline: its flag is how cancel works
# Nav2 plugin names a parameters file may already use -> the cprpn planner closest to each
NAV2_PLUGINS = {
    "nav2_navfn_planner::NavfnPlanner": "astar",
    "nav2_navfn_planner/NavfnPlanner": "astar",
    "nav2_smac_planner::SmacPlanner2D": "astar",
    "nav2_smac_planner/SmacPlanner2D": "astar",
    "nav2_smac_planner::SmacPlannerHybrid": "hybrid-astar",
    "nav2_smac_planner/SmacPlannerHybrid": "hybrid-astar",
    "nav2_theta_star_planner::ThetaStarPlanner": "anyangle",
    "nav2_theta_star_planner/ThetaStarPlanner": "anyangle",
}
SPEC_KEYS = ("plugin", "robot_radius", "threshold", "max_planning_time", "robot_model",
             "turning_radius", "footprint", "cost_penalty")
TF_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
TF_STATIC_QOS = QoSProfile(depth=100, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                           reliability=ReliabilityPolicy.RELIABLE)


class PlanError(Exception):
    """A request that gets an error code: ``kind`` is the code's name (``GOAL_OCCUPIED``...)."""

    def __init__(self, kind: str, msg: str) -> None:
        super().__init__(msg)
        self.kind = kind


@dataclass(frozen=True)
class PlannerSpec:
    """One ``planner_plugins`` entry: a cprpn planner and the options a Nav2 YAML gives it.

    ``cost_penalty`` > 0 (with a costmap) weighs cell cost in the search, as Smac's
    ``cost_penalty``; 0 plans on the lethal/inscribed mask alone."""

    id: str
    planner: str
    robot_radius: float = ROBOT_RADIUS_M
    threshold: float = -1.0
    max_planning_time: float = DEFAULT_MAX_PLANNING_TIME_S
    robot_model: str = "holonomic"
    turning_radius: float = 1.0
    footprint: tuple = (0.0,)
    cost_penalty: float = 0.0
    robot: object = field(default=None, compare=False)

    @property
    def options(self) -> dict:
        """The PlannerCache options (the corridor threshold, where it applies and is set)."""
        return {"threshold": self.threshold} \
            if capabilities(self.planner).region_rule and self.threshold >= 0 else {}


def planner_specs(params: dict) -> dict[str, PlannerSpec]:
    """``{id: PlannerSpec}`` from the node's parameters (``planner_plugins``, ``<id>.<key>``),
    in ``planner_plugins`` order; ConfigError with one line for a bad entry."""
    ids = list(params.get("planner_plugins") or [DEFAULT_PLANNER_ID])
    if not ids or not all(isinstance(i, str) and i for i in ids) or len(set(ids)) != len(ids):
        raise ConfigError(f"planner_plugins must be a list of distinct ids, got {ids!r}")
    specs = {}
    for pid in ids:
        given = {k: params[f"{pid}.{k}"] for k in SPEC_KEYS if f"{pid}.{k}" in params}
        name = NAV2_PLUGINS.get(given.get("plugin", "cprpn"), given.get("plugin", "cprpn"))
        if name not in planner_names():
            raise ConfigError(f"{pid}.plugin must be a cprpn planner ({', '.join(planner_names())}) "
                              f"or one of {', '.join(sorted(set(NAV2_PLUGINS)))}, got {given['plugin']!r}")
        values = {k: check_parameter(k, v) for k, v in given.items()
                  if k in ("robot_radius", "threshold", "robot_model", "turning_radius", "footprint")}
        if "max_planning_time" in given:
            values["max_planning_time"] = _non_negative(f"{pid}.max_planning_time",
                                                        given["max_planning_time"])
        kinematic = capabilities(name).kinematic
        model = values.get("robot_model", "car" if kinematic else "holonomic")
        values["robot_model"] = model
        if "cost_penalty" in given:
            values["cost_penalty"] = check_cost_penalty(given["cost_penalty"], name,
                                                        kinematic=model != "holonomic",
                                                        name=f"{pid}.cost_penalty")
        if model != "holonomic" and not kinematic:
            raise ConfigError(f"{pid}: a {model} robot needs a kinematic planner (cprpn-hybrid or "
                              f"hybrid-astar), not {name}")
        if model == "holonomic" and kinematic:
            raise ConfigError(f"{pid}: planner {name} plans for a car or dubins robot: set "
                              f"{pid}.robot_model")
        spec = PlannerSpec(pid, name, **{k: tuple(v) if k == "footprint" else v for k, v in values.items()})
        try:
            robot = robot_of({"robot_model": spec.robot_model, "turning_radius": spec.turning_radius,
                              "footprint": list(spec.footprint), "robot_radius": spec.robot_radius})
        except ConfigError as e:
            raise ConfigError(f"{pid}: {e}") from None
        specs[pid] = PlannerSpec(**{**spec.__dict__, "robot": robot})
    return specs


# the node's own parameters (beside the planner entries), and those every rclpy node has
NODE_PARAMETERS = ("planner_plugins", "global_frame", "robot_base_frame", "map_topic",
                   "costmap_topic", "costmap_update_timeout")
RCLPY_PARAMETERS = ("use_sim_time", "start_type_description_service")


def unused_parameters(params: dict, specs: dict[str, PlannerSpec], on_costmap: bool) -> list[str]:
    """The parameters given that cprpn does not read, sorted. Why: a Nav2 parameters file holds
    many that only Nav2's own plugins read (``expected_planner_frequency``, ``GridBased.tolerance``,
    ...); they are accepted, so the file works as it is, and named in a warning, so none is
    ignored silently. On a costmap a point robot's ``<id>.robot_radius`` is one of them (the
    costmap's inscribed cells are the inflation)."""
    used = set(NODE_PARAMETERS) | set(RCLPY_PARAMETERS)
    for pid, spec in specs.items():
        point_on_costmap = on_costmap and spec.robot is None
        used |= {f"{pid}.{k}" for k in SPEC_KEYS if not (point_on_costmap and k == "robot_radius")}
    return sorted(n for n in params if n not in used and not n.startswith("qos_overrides."))


def _non_negative(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
            or value < 0:
        raise ConfigError(f"{name} must be a number >= 0, got {value!r}")
    return float(value)


@dataclass
class _MapState:
    """One map or costmap update, converted once: the blocked cells, the planning grids (by
    :meth:`Nav2PlannerServer._grid_key`: a robot radius, or the footprint's lethal-cell grid;
    made when the update arrives) and, for a costmap, the cell costs."""

    grid: OccupancyGrid
    frame: str
    costmap: Costmap | None
    planning: dict[float | str, OccupancyGrid]
    cost: np.ndarray | None        # the costmap's cell costs in [0, 1] (cost-aware search)
    clearance_px: np.ndarray       # distance (px) of every cell to the nearest lethal cell


class Nav2PlannerServer(LifecycleNode):
    """``planner_server``: see the module docstring."""

    executor_threads = 4  # a plan, a cancel, a map update and a TF message at once

    def __init__(self, **node_kwargs) -> None:
        node_kwargs.setdefault("allow_undeclared_parameters", True)
        node_kwargs.setdefault("automatically_declare_parameters_from_overrides", True)
        super().__init__(node_kwargs.pop("node_name", NODE_NAME), **node_kwargs)
        for name, default in (("planner_plugins", [DEFAULT_PLANNER_ID]), ("global_frame", "map"),
                              ("robot_base_frame", "base_link"), ("map_topic", "/map"),
                              ("costmap_topic", ""),
                              ("costmap_update_timeout", DEFAULT_COSTMAP_UPDATE_TIMEOUT_S)):
            if not self.has_parameter(name):
                self.declare_parameter(name, default)
        self.planners = PlannerCache()
        self.specs: dict[str, PlannerSpec] = {}
        self.tf = TfBuffer()
        self._lock = threading.Condition()  # guards _map; notified when a map arrives
        self._map: _MapState | None = None
        self._active = False
        self._running: dict[bytes, object] = {}  # goal id -> its deadline (cancel sets its flag)
        self._entities: list = []  # what configure created and cleanup destroys
        self._map_timeout = DEFAULT_COSTMAP_UPDATE_TIMEOUT_S
        self._busy = BusyCount()  # callbacks running (see wait_idle)

    # ------------------------------------------------------------------ the spin loop's needs
    def log_ready(self) -> None:
        self.get_logger().info(f"ready: lifecycle node {self.get_name()} unconfigured, waiting "
                               f"for configure (Nav2's lifecycle manager or ros2 lifecycle set)")

    def wait_idle(self, timeout_s: float) -> bool:
        return self._busy.wait_idle(timeout_s)

    # ------------------------------------------------------------------ lifecycle
    def on_configure(self, state) -> TransitionCallbackReturn:
        from nav2_msgs.action import ComputePathThroughPoses, ComputePathToPose
        from tf2_msgs.msg import TFMessage

        try:
            params = {name: p.value for name, p in self.get_parameters_by_prefix("").items()}
            self.specs = planner_specs(params)
            unused = unused_parameters(params, self.specs, bool(self.get_parameter("costmap_topic").value))
            if unused:
                self.get_logger().warning(f"parameters cprpn does not read (accepted, unused): "
                                          f"{', '.join(unused)}")
            self._map_timeout = _non_negative("costmap_update_timeout",
                                              self.get_parameter("costmap_update_timeout").value)
            costly = [f"{s.id}.cost_penalty" for s in self.specs.values() if s.cost_penalty > 0]
            if costly and not self.get_parameter("costmap_topic").value:
                raise ConfigError(f"{', '.join(costly)} weighs the costmap's costs, but there is "
                                  f"none: set costmap_topic (e.g. /global_costmap/costmap)")
            t0 = time.perf_counter()
            warmed = set()
            for spec in self.specs.values():  # one-time costs now, not on a request's deadline
                planner = self.planners.get(spec.planner, **spec.options)
                if (id(planner), spec.robot) not in warmed:
                    warmed.add((id(planner), spec.robot))
                    planner.warm_up(spec.robot)  # kernels, the network's first forward, OMPL
            if costly:
                warm_up_cost_search()
            self.get_logger().info(f"planners loaded and warmed up in {time.perf_counter() - t0:.1f} s")
        except ConfigError as e:
            self.get_logger().error(f"configure failed: {e}")
            return TransitionCallbackReturn.FAILURE
        group = ReentrantCallbackGroup()
        self.plan_pub = self.create_lifecycle_publisher(PathMsg, "plan", 1)
        costmap_topic = self.get_parameter("costmap_topic").value
        topic = costmap_topic or self.get_parameter("map_topic").value
        self._entities = [
            self.plan_pub,
            self.create_subscription(OccupancyGridMsg, topic,
                                     lambda m: self._on_map(m, bool(costmap_topic)), LATCHED,
                                     callback_group=group),
            self.create_subscription(TFMessage, "/tf", lambda m: self.tf.add(m, static=False),
                                     TF_QOS, callback_group=group),
            self.create_subscription(TFMessage, "/tf_static", lambda m: self.tf.add(m, static=True),
                                     TF_STATIC_QOS, callback_group=group),
        ]
        for action, name, through in ((ComputePathToPose, "compute_path_to_pose", False),
                                      (ComputePathThroughPoses, "compute_path_through_poses", True)):
            self._entities.append(ActionServer(
                self, action, name, lambda gh, t=through, a=action: self._execute(gh, a, t),
                goal_callback=self._on_goal, cancel_callback=self._on_cancel,
                callback_group=group))
        ids = ", ".join(f"{s.id} -> {s.planner}" for s in self.specs.values())
        self.get_logger().info(f"configured: planners {ids}; planning on {topic}"
                               f"{' (costmap)' if costmap_topic else ''}")
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state) -> TransitionCallbackReturn:
        self._active = True
        self.get_logger().info("active: serving compute_path_to_pose, compute_path_through_poses")
        return super().on_activate(state)

    def on_deactivate(self, state) -> TransitionCallbackReturn:
        self._active = False
        self.get_logger().info("inactive: goals are rejected")
        return super().on_deactivate(state)

    def on_cleanup(self, state) -> TransitionCallbackReturn:
        self._release()
        self.get_logger().info("cleaned up: unconfigured")
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state) -> TransitionCallbackReturn:
        self._active = False
        self._release()
        self.get_logger().info("shut down: finalized")
        return TransitionCallbackReturn.SUCCESS

    def _release(self) -> None:
        for flag in list(self._running.values()):
            flag[0] = 1  # running plans stop
        for entity in self._entities:
            if isinstance(entity, ActionServer):
                entity.destroy()
            elif entity is self.plan_pub:
                self.destroy_lifecycle_publisher(entity)
            else:
                self.destroy_subscription(entity)
        self._entities = []
        with self._lock:
            self._map = None

    # ------------------------------------------------------------------ map / costmap
    def _on_map(self, msg: OccupancyGridMsg, is_costmap: bool) -> None:
        with self._busy.running():
            try:
                costmap = costmap_from_msg(msg) if is_costmap else None
                grid = costmap.blocked_grid() if costmap is not None else grid_from_msg(msg)
            except CprpnError as e:
                with self._lock:
                    self._map = None
                self.get_logger().error(f"map refused: {e}; no map until a valid one arrives")
                return
            planning = {}
            for spec in self.specs.values():  # every configured radius, once per update
                key = self._grid_key(spec, costmap is not None)
                if key not in planning:
                    planning[key] = costmap.blocked_grid(inscribed=False) if key == FOOTPRINT_ON_COSTMAP \
                        else grid.inflate(key) if key > 0 else grid
            lethal = costmap.lethal() if costmap is not None else grid.occupied
            state = _MapState(grid, msg.header.frame_id or self.get_parameter("global_frame").value,
                              costmap, planning, costmap.cell_cost() if costmap is not None else None,
                              lethal_distance(lethal))
            with self._lock:
                self._map = state
                self._lock.notify_all()
            self.get_logger().info(f"{'costmap' if costmap else 'map'}: {grid.width}x{grid.height} "
                                   f"at {grid.resolution} m/px, frame {state.frame!r}")

    @staticmethod
    def _grid_key(spec: PlannerSpec, costmap: bool) -> float | str:
        """Which planning grid ``spec`` plans on: the map inflated by its robot radius; for a
        kinematic robot (its footprint is checked instead) the map as it is, or on a costmap its
        lethal and unknown cells (:data:`FOOTPRINT_ON_COSTMAP`); for a point robot on a costmap
        the lethal, inscribed and unknown cells (the inscribed ones are the inflation)."""
        if costmap:
            return FOOTPRINT_ON_COSTMAP if spec.robot is not None else 0.0
        return 0.0 if spec.robot is not None else spec.robot_radius

    # ------------------------------------------------------------------ actions
    def _on_goal(self, goal_request) -> GoalResponse:
        return GoalResponse.ACCEPT if self._active else GoalResponse.REJECT

    def _on_cancel(self, goal_handle) -> CancelResponse:
        flag = self._running.get(bytes(goal_handle.goal_id.uuid))
        if flag is not None:
            flag[0] = 1  # the planner's kernels poll it: the plan returns now
        with self._lock:
            self._lock.notify_all()  # a request waiting for its first map looks again
        return CancelResponse.ACCEPT

    def _wait_for_map(self, goal_handle) -> None:
        """Wait up to ``costmap_update_timeout`` for a first map (a request may come before the
        latched map or costmap has arrived, as Nav2's planner server waits for its costmap);
        TIMEOUT when none came. Not on the planning clock."""
        timeout = self._map_timeout
        with self._lock:
            self._lock.wait_for(lambda: self._map is not None or goal_handle.is_cancel_requested,
                                timeout)
            ready = self._map is not None
        if not ready and not goal_handle.is_cancel_requested:
            topic = self.get_parameter("costmap_topic").value or self.get_parameter("map_topic").value
            raise PlanError("TIMEOUT", f"no map within costmap_update_timeout {timeout:g} s "
                                       f"(nothing valid received on {topic})")

    def _execute(self, goal_handle, action, through: bool):
        with self._busy.running():
            return self._answer(goal_handle, action, through)

    def _answer(self, goal_handle, action, through: bool):
        t0 = time.perf_counter()
        req = goal_handle.request
        result = action.Result()
        key = bytes(goal_handle.goal_id.uuid)
        try:
            spec = self._spec(req.planner_id)
            self._wait_for_map(goal_handle)
            stop = start_clock(time_limit(spec.max_planning_time or NO_LIMIT_S))
            self._running[key] = stop.deadline.flag
            if goal_handle.is_cancel_requested:
                stop.deadline.flag[0] = 1
            goals = list(req.goals.goals) if through else [req.goal]
            if through and not goals:
                raise PlanError("NO_VIAPOINTS_GIVEN", "no goals given")
            result.path = self._plan(spec, req, goals, stop, t0, bool(goal_handle.is_cancel_requested))
            result.error_code = action.Result.NONE
        except PlanError as e:
            result.error_code = getattr(action.Result, e.kind)
            result.error_msg = str(e)
        except Exception as e:  # noqa: BLE001 (a planner bug must not take the node down)
            result.error_code = action.Result.UNKNOWN
            result.error_msg = f"internal error: {type(e).__name__}: {e}"
            self.get_logger().error(f"{result.error_msg}\n{traceback.format_exc()}")
        finally:
            self._running.pop(key, None)
        dt = time.perf_counter() - t0
        result.planning_time.sec = int(dt)
        result.planning_time.nanosec = int((dt - int(dt)) * 1e9)
        if goal_handle.is_cancel_requested:
            goal_handle.canceled()
            self.get_logger().info(f"canceled after {dt * 1e3:.0f} ms")
        elif result.error_code == action.Result.NONE:
            goal_handle.succeed()
            self.plan_pub.publish(result.path)
        else:
            goal_handle.abort()
            self.get_logger().warning(f"no path (error {result.error_code}): {result.error_msg}")
        return result

    def _spec(self, planner_id: str) -> PlannerSpec:
        if not planner_id:
            return next(iter(self.specs.values()))
        spec = self.specs.get(planner_id)
        if spec is None:
            raise PlanError("INVALID_PLANNER", f"planner_id {planner_id!r} is not one of "
                                               f"{', '.join(self.specs)}")
        return spec

    def _plan(self, spec: PlannerSpec, req, goals: list, stop, t0: float, canceled: bool) -> PathMsg:
        with self._lock:
            state = self._map
        if state is None:
            raise PlanError("UNKNOWN", "no map yet (nothing valid received on the map topic)")
        grid = state.planning[self._grid_key(spec, state.costmap is not None)]
        start = self._robot_pose(state) if not req.use_start else self._in_map(req.start, state, "start")
        ends = [self._in_map(g, state, f"goal {i}" if len(goals) > 1 else "goal")
                for i, g in enumerate(goals)]
        stamp = self.get_clock().now().to_msg()
        poses: list = []
        leg_start = start
        for i, end in enumerate(ends):
            leg = self._leg(spec, state, grid, leg_start, end, goals[i], stop,
                            "start" if i == 0 else f"goal {i - 1}", f"goal {i}" if len(ends) > 1 else "goal")
            poses.extend(leg.poses if not poses else leg.poses[1:])
            leg_start = end
        out = PathMsg()
        out.header.frame_id, out.header.stamp = state.frame, stamp
        out.poses = poses
        self.get_logger().info(f"plan ({spec.id} -> {spec.planner}): {len(poses)} poses, "
                               f"{len(ends)} leg(s), {(time.perf_counter() - t0) * 1e3:.0f} ms")
        return out

    def _leg(self, spec, state, grid, start, end, goal_msg, stop, start_name, goal_name) -> PathMsg:
        (sx, sy), (gx, gy) = grid.world_to_pixel(np.array([start[:2], end[:2]]))
        ends = ((sx, sy), (gx, gy))
        if spec.robot is not None:
            ends = ((sx, sy, start[2]), (gx, gy, end[2]))
        try:
            problem = Problem(grid, *ends, robot=spec.robot)
        except InvalidPointError as e:
            which = "START" if e.name == "start" else "GOAL"
            name = start_name if e.name == "start" else goal_name
            where = "OUTSIDE_MAP" if "outside" in e.reason else "OCCUPIED"
            # a leg's start that is an earlier goal was checked as that goal: report the goal
            kind = f"{'GOAL' if name.startswith('goal') else which}_{where}"
            raise PlanError(kind, f"{name} ({end[0] if which == 'GOAL' else start[0]:.3f}, "
                                  f"{end[1] if which == 'GOAL' else start[1]:.3f}) m is {e.reason}") from None
        except CprpnError as e:
            raise PlanError("UNKNOWN", f"bad request: {e}") from None
        planner = self.planners.get(spec.planner, **spec.options)
        if spec.cost_penalty > 0 and state.cost is not None:
            result = cost_aware_plan(planner, problem, state.cost, spec.cost_penalty, stop)
        else:
            result = planner.solve(problem, stop)
        if result.status == TIMEOUT or (stop.deadline.flag[0] and result.status != OK):
            raise PlanError("TIMEOUT", f"no path within max_planning_time {spec.max_planning_time:g} s "
                                       f"(or canceled)")
        if not result.success:
            why = result.info.get("reason", "")
            what = "start and goal are not connected" if result.status == NO_PATH else \
                "the planner found none" if result.status == NOT_FOUND else str(result.status)
            raise PlanError("NO_VALID_PATH", f"no path from {start_name} to {goal_name}: {what}"
                                             f"{' (' + why + ')' if why else ''}")
        if result.poses is not None:
            return pose_path_msg(result.poses, grid, state.frame)
        return self._checked(spec, state, grid, problem, result.path, goal_msg)

    def _checked(self, spec: PlannerSpec, state: _MapState, grid: OccupancyGrid, problem: Problem,
                 path_px: np.ndarray, goal_msg) -> PathMsg:
        """The dense path message, after the independent validator passed the path on the
        planning grid (on a costmap: no lethal, inscribed or unknown cell; on /map: the map
        inflated by the robot radius); its clearance (and on a costmap its cost) is logged."""
        rep = validate_path(grid.free, path_px, problem.start, problem.goal)
        if not rep.ok:
            raise PlanError("UNKNOWN", f"internal error: {spec.planner}'s path fails validation "
                                       f"({rep.reason})")
        dense = densify(path_px, DENSE_STEP_PX)
        r = grid.resolution
        if state.costmap is not None:
            info = path_report(state.costmap, path_px, spec.cost_penalty, state.clearance_px, state.cost)
            what = (f"cost {info['cost_length_m']:.2f} m (penalty {spec.cost_penalty:g}), clearance "
                    f"{info['clearance_min_m']:.2f} m (median {info['clearance_median_m']:.2f} m)")
        else:
            clear = path_clearance(state.clearance_px, path_px)
            what = f"clearance {float(clear.min()) * r:.2f} m (median {float(np.median(clear)) * r:.2f} m)"
        self.get_logger().info(f"path ({spec.id}): {what}")
        return path_msg(dense, grid, state.frame, None, goal_msg.pose.orientation)

    # ------------------------------------------------------------------ frames
    def _robot_pose(self, state: _MapState) -> tuple[float, float, float]:
        base = self.get_parameter("robot_base_frame").value
        try:
            return self.tf.pose2d(state.frame, base)
        except LookupError as e:
            raise PlanError("TF_ERROR", f"use_start is false but the robot pose is unknown: {e}") from None

    def _in_map(self, pose: PoseStamped, state: _MapState, name: str) -> tuple[float, float, float]:
        """(x, y, yaw) of ``pose`` in the map frame (through TF when it is in another frame)."""
        frame = pose.header.frame_id.lstrip("/")
        p = pose.pose
        if not frame:
            raise PlanError("TF_ERROR", f"{name} has an empty frame_id: set it to {state.frame!r}")
        x, y, yaw = p.position.x, p.position.y, yaw_of(p.orientation)
        if frame != state.frame:
            try:
                tx, ty, tyaw = self.tf.pose2d(state.frame, frame)
            except LookupError as e:
                raise PlanError("TF_ERROR", f"{name} is in frame {frame!r}: {e}") from None
            c, s = math.cos(tyaw), math.sin(tyaw)
            x, y, yaw = tx + c * x - s * y, ty + s * x + c * y, yaw + tyaw
        return x, y, math.atan2(math.sin(yaw), math.cos(yaw))

