"""The ROS 2 planner node ``cprpn_planner`` (rclpy): move_base's ``make_plan`` contract on /map.

- subscribes ``/map`` (nav_msgs/OccupancyGrid, transient local, as map_server publishes it);
  a message that cannot be planned on (rotated origin, bad data) is refused with a logged reason
  and the node then has no map;
- serves ``~/make_plan`` (nav_msgs/srv/GetPlan; ``/cprpn_planner/make_plan``): start and goal
  poses in the map frame -> nav_msgs/Path in the map frame, poses at most one map cell apart
  (as Nav2's planners answer: controllers expect it), each facing the next, the last with the
  goal's orientation; an empty path, with the reason logged, for a bad request (no map yet, a
  pose in another frame or with an empty ``frame_id``, outside the map, in an obstacle) or when
  no path exists. An empty ``frame_id`` is refused, as move_base and Nav2 refuse it: a client
  that forgot the header would otherwise be planned for in whatever frame the map has;
- publishes the last plan on ``~/plan`` (nav_msgs/Path) and the corridor the planner searched on
  ``~/corridor`` (nav_msgs/OccupancyGrid, 100 inside: the proposed region on free cells, the
  pixels ``region_px`` counts), both latched (transient local);
- re-plans the last query when a new map arrives.

Parameters (read at every request, checked when set): ``robot_radius`` (m), ``planner`` (a
registry name), ``threshold`` (fixed corridor cut-off in [0, 1] for the learned planner; < 0:
the rule stored with the weights), ``time_limit`` (s per plan, as ``cprpn plan --time-limit``;
0: the planner's own stop condition), and the robot model (issue 20): ``robot_model``
(holonomic, car or dubins), ``turning_radius`` (m), ``footprint`` ([length, width] or [length,
width, offset] in m; empty: a disk of ``robot_radius``). For a car or dubins robot the request's
start and goal orientations are the poses' headings, the map is not inflated (the footprint is
the robot), the planner must be a kinematic one (default ``cprpn-hybrid`` when ``robot_model``
is given at start, as ``-p robot_model:=car``) and the path's poses carry the robot's body
heading (:func:`cprpn.ros.convert.pose_path_msg`) instead of "each pose faces the next". The numeric ones are dynamically typed so that an integer
(``-p robot_radius:=1``, a ROS habit) is as good as a double; the checks are the CLI's own
(``check_robot_radius``, ``check_threshold``).
The planner is built once per (planner, threshold) and kept: the network loads once.

Stopping (:func:`spin`): SIGINT and SIGTERM (Ctrl-C; ``docker stop``, systemd, ``ros2 launch``)
both stop the node within about a second, even during a plan (one still running after
``cprpn.serve.signals.STOP_GRACE_S`` is abandoned); the exit status is 128 + the signal: 130
after SIGINT, 143 after SIGTERM (for systemd: ``SuccessExitStatus=143``).
"""
from __future__ import annotations

import math
import threading
import traceback
from dataclasses import dataclass

import numpy as np
import rclpy
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import OccupancyGrid as OccupancyGridMsg
from nav_msgs.msg import Path as PathMsg
from nav_msgs.srv import GetPlan
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from cprpn.errors import ConfigError, CprpnError
from cprpn.maps.grid import ROBOT_RADIUS_M, OccupancyGrid, check_robot_radius
from cprpn.planning.api import default_planner
from cprpn.planning.problem import Problem
from cprpn.planning.region_rule import check_threshold
from cprpn.kinematics.robot import DEFAULT_TURNING_RADIUS_M, MODELS, robot_from_options
from cprpn.planning.registry import capabilities, planner_names
from cprpn.planning.service import PlannerCache
from cprpn.planning.smooth import DENSE_STEP_PX, densify
from cprpn.planning.stop import time_limit
from cprpn.ros.convert import corridor_msg, grid_from_msg, path_msg, pose_path_msg, yaw_of
from cprpn.serve.signals import BusyCount, Interrupted, StopSignals, leave_if_busy

NODE_NAME = "cprpn_planner"
DEFAULT_FRAME = "map"
NO_THRESHOLD = -1.0  # the ``threshold`` parameter's "not given": use the weights' rule
NO_TIME_LIMIT = 0.0  # the ``time_limit`` parameter's "not given": the planner's own stop
PARAMETERS = ("robot_radius", "planner", "threshold", "time_limit", "robot_model", "turning_radius",
              "footprint")
SPIN_PERIOD_S = 0.1  # how often the spin loop looks for a stop signal

# map_server's QoS: a late subscriber still gets the last map
LATCHED = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                     reliability=ReliabilityPolicy.RELIABLE)


@dataclass
class _MapState:
    grid: OccupancyGrid           # as received (unknown occupied)
    frame: str
    inflated: dict                # robot radius -> inflated grid (usually one entry)


class PlannerNode(Node):
    """``cprpn_planner``; see the module docstring for topics, service and parameters."""

    def __init__(self, **node_kwargs) -> None:
        super().__init__(NODE_NAME, **node_kwargs)
        numeric = {"dynamic_typing": True}  # an integer is as good as a double (robot_radius:=1)
        self.declare_parameter("robot_radius", ROBOT_RADIUS_M, ParameterDescriptor(
            description="robot radius in metres: obstacles are inflated by it", **numeric))
        self.declare_parameter("robot_model", "holonomic", ParameterDescriptor(
            description="holonomic (a point on the map inflated by robot_radius), car (Reeds-Shepp) or "
                        "dubins (forward only)"))
        self.declare_parameter("turning_radius", DEFAULT_TURNING_RADIUS_M, ParameterDescriptor(
            description="minimum turning radius in metres (car, dubins)", **numeric))
        self.declare_parameter("footprint", [0.0], ParameterDescriptor(
            description="[length, width] or [length, width, offset] in metres (car, dubins); [0.0]: a "
                        "disk of robot_radius", **numeric))
        kinematic = self.get_parameter("robot_model").value in ("car", "dubins")
        self.declare_parameter("planner", default_planner(kinematic=kinematic), ParameterDescriptor(
            description=f"planner name: {', '.join(planner_names())}"))
        self.declare_parameter("threshold", NO_THRESHOLD, ParameterDescriptor(
            description="fixed corridor probability cut-off in [0, 1] for the cprpn planner; "
                        "< 0: the rule stored with the weights", **numeric))
        self.declare_parameter("time_limit", NO_TIME_LIMIT, ParameterDescriptor(
            description="seconds a plan may take; 0: the planner's own stop condition", **numeric))
        checked = self._check_parameters([self.get_parameter(n) for n in PARAMETERS])
        if not checked.successful:  # a bad override given at start
            raise ConfigError(checked.reason)
        self.add_on_set_parameters_callback(self._check_parameters)

        self.planners = PlannerCache()
        self._lock = threading.Lock()
        self._map: _MapState | None = None
        self._last_query: tuple[PoseStamped, PoseStamped] | None = None
        self.last_reason: str | None = None  # why the last plan was empty (None: it was not)
        self._busy = BusyCount()               # callbacks running (see wait_idle)
        self._planner()  # build (load the network) now, not on the first request

        self.plan_pub = self.create_publisher(PathMsg, "~/plan", LATCHED)
        self.corridor_pub = self.create_publisher(OccupancyGridMsg, "~/corridor", LATCHED)
        self.create_subscription(OccupancyGridMsg, "/map", self._on_map, LATCHED,
                                 callback_group=MutuallyExclusiveCallbackGroup())
        self.create_service(GetPlan, "~/make_plan", self._on_make_plan,
                            callback_group=MutuallyExclusiveCallbackGroup())

    def log_ready(self) -> None:
        """The line a supervisor or test waits for: logged once the node spins."""
        p = self._params()
        self.get_logger().info(f"ready: planner {p['planner']}, robot_radius {p['robot_radius']:g} m, "
                               f"waiting for /map")

    def wait_idle(self, timeout_s: float) -> bool:
        """True once no callback runs (False if one still does after ``timeout_s``)."""
        return self._busy.wait_idle(timeout_s)

    # ------------------------------------------------------------------ parameters
    def _params(self) -> dict:
        """The parameters as checked values (floats for the numeric ones)."""
        return {name: check_parameter(name, self.get_parameter(name).value) for name in PARAMETERS}

    def _check_parameters(self, params) -> SetParametersResult:
        for p in params:
            try:
                check_parameter(p.name, p.value)
            except ConfigError as e:
                return SetParametersResult(successful=False, reason=str(e))
        return SetParametersResult(successful=True)

    def _planner(self):
        p = self._params()
        options = {"threshold": p["threshold"]} \
            if capabilities(p["planner"]).region_rule and p["threshold"] >= 0 else {}  # where it applies
        return self.planners.get(p["planner"], **options)

    # ------------------------------------------------------------------ map
    def _on_map(self, msg: OccupancyGridMsg) -> None:
        with self._busy.running():
            self._take_map(msg)

    def _take_map(self, msg: OccupancyGridMsg) -> None:
        try:
            grid = grid_from_msg(msg)
        except CprpnError as e:
            with self._lock:
                self._map = None
            self.get_logger().error(f"/map refused: {e}; no map until a valid one arrives")
            return
        frame = msg.header.frame_id or DEFAULT_FRAME
        with self._lock:
            self._map = _MapState(grid, frame, {})
            query = self._last_query
        self.get_logger().info(f"/map: {grid.width}x{grid.height} at {grid.resolution} m/px, "
                               f"origin {grid.origin}, frame {frame!r}")
        if query is not None:
            self.get_logger().info("new map: re-planning the last query")
            try:
                self.plan(*query)
            except Exception as e:  # noqa: BLE001 (as in _on_make_plan)
                self.get_logger().error(f"re-plan failed: {type(e).__name__}: {e}\n"
                                        f"{traceback.format_exc()}")

    def _inflated(self, state: _MapState, radius: float) -> OccupancyGrid:
        with self._lock:
            g = state.inflated.get(radius)
        if g is None:
            g = state.grid.inflate(radius)
            with self._lock:
                state.inflated.clear()  # keep one radius: parameters rarely change
                state.inflated[radius] = g
        return g

    # ------------------------------------------------------------------ planning
    def _on_make_plan(self, request: GetPlan.Request, response: GetPlan.Response) -> GetPlan.Response:
        with self._busy.running():
            return self._answer(request, response)

    def _answer(self, request: GetPlan.Request, response: GetPlan.Response) -> GetPlan.Response:
        try:
            response.plan = self.plan(request.start, request.goal)
        except Exception as e:  # noqa: BLE001 (a planner bug must not take the node down)
            self.last_reason = f"internal error: {type(e).__name__}: {e}"
            self.get_logger().error(f"make_plan: empty path: {self.last_reason}\n"
                                    f"{traceback.format_exc()}")
            response.plan.header.frame_id = self._map.frame if self._map else DEFAULT_FRAME
        return response

    def plan(self, start: PoseStamped, goal: PoseStamped) -> PathMsg:
        """Plan start -> goal; publish and return the path, densified to one pose per map cell
        (empty, with ``last_reason`` set and logged, when the request is bad or there is no
        path)."""
        with self._lock:
            state = self._map
        stamp = self.get_clock().now().to_msg()
        frame = state.frame if state is not None else DEFAULT_FRAME
        out = PathMsg()
        out.header.frame_id, out.header.stamp = frame, stamp
        region = grid = None
        problem, grid, reason = self._problem(state, start, goal)
        if problem is not None:
            result = self._planner().solve(problem, self._stop())
            # the corridor searched: the proposed region on free cells (what region_px counts)
            region = None if result.proposal is None else result.proposal.region & grid.free
            if result.success and result.poses is not None:  # a kinematic plan: body headings
                out = pose_path_msg(result.poses, grid, frame, stamp)
                self._log_plan(result, grid, region)
            elif result.success:
                out = path_msg(densify(result.path, DENSE_STEP_PX), grid, frame, stamp,
                               goal.pose.orientation)
                self._log_plan(result, grid, region)
            else:
                why = result.info.get("reason", "")
                reason = f"no path ({result.status}{': ' + why if why else ''})"
        self.last_reason = reason
        if reason is not None:
            self.get_logger().warning(f"make_plan: empty path: {reason}")
        self.plan_pub.publish(out)
        if region is not None:
            self.corridor_pub.publish(corridor_msg(region, grid, frame, stamp))
        return out

    def _problem(self, state: _MapState | None, start: PoseStamped, goal: PoseStamped):
        """(Problem, inflated grid, None) for a good request, else (None, grid or None, reason)."""
        if state is None:
            return None, None, "no map yet (nothing valid received on /map)"
        for name, pose in (("start", start), ("goal", goal)):
            if not pose.header.frame_id:
                return None, None, (f"{name} has an empty frame_id: set it to the map's frame "
                                    f"{state.frame!r}")
            if pose.header.frame_id != state.frame:
                return None, None, (f"{name} is in frame {pose.header.frame_id!r}, the map is in "
                                    f"{state.frame!r}")
        with self._lock:
            self._last_query = (start, goal)
        params = self._params()
        try:
            robot = robot_of(params)
        except ConfigError as e:
            return None, None, f"bad robot parameters: {e}"
        if robot is not None and not capabilities(params["planner"]).kinematic:
            return None, None, (f"planner {params['planner']} plans for a point robot; a {robot.model} robot "
                                f"needs a kinematic planner (set planner to cprpn-hybrid or hybrid-astar)")
        grid = self._inflated(state, 0.0 if robot is not None else params["robot_radius"])
        xy = np.array([[start.pose.position.x, start.pose.position.y],
                       [goal.pose.position.x, goal.pose.position.y]], dtype=float)
        (sx, sy), (gx, gy) = grid.world_to_pixel(xy)
        ends = ((sx, sy), (gx, gy))
        if robot is not None:  # the orientations are the poses' headings
            ends = ((sx, sy, yaw_of(start.pose.orientation)), (gx, gy, yaw_of(goal.pose.orientation)))
        try:
            return Problem(grid, *ends, robot=robot), grid, None
        except CprpnError as e:
            (ax, ay), (bx, by) = xy
            return None, grid, (f"bad request: {e} (pixels; start ({ax:.3f}, {ay:.3f}) m, goal "
                                f"({bx:.3f}, {by:.3f}) m)")

    def _stop(self):
        t = self._params()["time_limit"]
        return time_limit(t) if t > 0 else None

    def _log_plan(self, result, grid: OccupancyGrid, region) -> None:
        rung = f", rung {result.rung}" if result.rung is not None else ""
        reg = f", region {int(region.sum())} px" if region is not None else ""
        self.get_logger().info(
            f"plan: {len(result.path)} points, {result.length_px * grid.resolution:.2f} m, "
            f"{result.timings.get('total', 0.0) * 1e3:.0f} ms ({result.planner}{rung}{reg})")


def check_parameter(name: str, value):
    """``value`` as parameter ``name`` holds it (a float for the numeric ones), else ConfigError
    with a one-line reason: the checks ``cprpn ros``'s options and the CLI use."""
    if name == "robot_radius":
        return check_robot_radius(value, "robot_radius")
    if name == "threshold":
        t = _number(name, value, "a number in [0, 1], or < 0 for the weights' rule")
        return t if t < 0 else check_threshold(value, "threshold")
    if name == "time_limit":
        t = _number(name, value, "a number of seconds >= 0")
        if not (math.isfinite(t) and t >= 0):
            raise ConfigError(f"time_limit must be a number of seconds >= 0, got {value!r}")
        return t
    if name == "planner" and value not in planner_names():
        raise ConfigError(f"planner must be one of {', '.join(planner_names())}, got {value!r}")
    if name == "robot_model" and value not in MODELS:
        raise ConfigError(f"robot_model must be one of {', '.join(MODELS)}, got {value!r}")
    if name == "turning_radius":
        t = _number(name, value, "a positive number of metres")
        if not (math.isfinite(t) and t > 0):
            raise ConfigError(f"turning_radius must be a positive number of metres, got {value!r}")
        return t
    if name == "footprint":
        v = [float(x) for x in value] if isinstance(value, (list, tuple)) else None
        if v is None or not (v == [0.0] or (len(v) in (2, 3) and all(math.isfinite(x) for x in v)
                                            and v[0] > 0 and v[1] > 0)):
            raise ConfigError(f"footprint must be [length, width] or [length, width, offset] in metres "
                              f"(or [0.0]: a disk), got {value!r}")
        return v
    return value


def robot_of(params: dict):
    """The robot the parameters describe (None: a point robot on the inflated map)."""
    if params["robot_model"] == "holonomic":
        return None
    footprint = None if params["footprint"] == [0.0] else tuple(params["footprint"])
    return robot_from_options(params["robot_model"], params["turning_radius"], footprint,
                              params["robot_radius"])


def _number(name: str, value, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{name} must be {what}, got {value!r}")
    return float(value)


def spin(args: list[str] | None = None, node_class: type | None = None, **node_kwargs) -> int:
    """Run the node until SIGINT/SIGTERM or an external shutdown; returns the exit status
    (0, or 130 / 143 after SIGINT / SIGTERM). Two executor threads: a map may arrive while
    planning. ConfigError for a bad parameter or bad ``--ros-args``. ``node_class`` (default
    :class:`PlannerNode`; the Nav2 server passes its own) needs ``log_ready`` and ``wait_idle``.

    rclpy's own signal handlers are not installed: they shut the context down and the executor
    then waits for a running plan however long it takes (a SIGTERM mid-plan kept the node for
    the whole plan); here the spin loop sees the signal within SPIN_PERIOD_S and a plan still
    running after STOP_GRACE_S is abandoned."""
    from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
    from rclpy.signals import SignalHandlerOptions

    node = executor = None
    with StopSignals() as stop:
        try:
            try:
                rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
            except _rclpy.RCLError as e:
                raise ConfigError(f"--ros-args: {_rcl_reason(e)}") from None
            node = (node_class or PlannerNode)(**node_kwargs)
            executor = MultiThreadedExecutor(num_threads=getattr(node, "executor_threads", 2))
            executor.add_node(node)
            stop.serving()  # from now on the loop below looks at stop.signum
            if stop.signum is None:
                node.log_ready()
            while stop.signum is None and rclpy.ok():
                executor.spin_once(timeout_sec=SPIN_PERIOD_S)
        except (Interrupted, ExternalShutdownException):
            pass
        finally:
            stop.serving()
            if node is not None:
                if stop.signum is not None:
                    node.get_logger().info(f"{stop.name}: stopping")
                leave_if_busy(node.wait_idle, stop.exit_code, node.get_logger().warning)
            if executor is not None:
                executor.shutdown(timeout_sec=0)
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown()
    return stop.exit_code


def _rcl_reason(e: Exception) -> str:
    """rcl's message without its source locations (", at /project/src/...")."""
    return str(e).split(", at /")[0].removeprefix("failed to initialize rcl: ")
