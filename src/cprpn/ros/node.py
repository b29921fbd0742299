"""The ROS 2 planner node ``cprpn_planner`` (rclpy): move_base's ``make_plan`` contract on /map.

- subscribes ``/map`` (nav_msgs/OccupancyGrid, transient local, as map_server publishes it);
  a message that cannot be planned on (rotated origin, bad data) is refused with a logged reason
  and the node then has no map;
- serves ``~/make_plan`` (nav_msgs/srv/GetPlan; ``/cprpn_planner/make_plan``): start and goal
  poses in the map frame -> nav_msgs/Path in the map frame; an empty path, with the reason
  logged, for a bad request (no map yet, wrong frame, outside the map, in an obstacle) or when
  no path exists;
- publishes the last plan on ``~/plan`` (nav_msgs/Path) and the corridor the planner proposed on
  ``~/corridor`` (nav_msgs/OccupancyGrid, 100 inside), both latched (transient local);
- re-plans the last query when a new map arrives.

Parameters (read at every request, checked when set): ``robot_radius`` (m), ``planner`` (a
registry name), ``threshold`` (fixed corridor cut-off for the learned planner; < 0: the rule
stored with the weights), ``time_limit`` (s per plan, as ``cprpn plan --time-limit``; 0: the
planner's own stop condition).
The planner is built once per (planner, threshold) and kept: the network loads once.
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
from cprpn.maps.grid import ROBOT_RADIUS_M, OccupancyGrid
from cprpn.planning.api import default_planner
from cprpn.planning.problem import Problem
from cprpn.planning.registry import planner_names
from cprpn.planning.service import PlannerCache, plan_with_proposal
from cprpn.planning.stop import time_limit
from cprpn.ros.convert import corridor_msg, grid_from_msg, path_msg

NODE_NAME = "cprpn_planner"
DEFAULT_FRAME = "map"
NO_THRESHOLD = -1.0  # the ``threshold`` parameter's "not given": use the weights' rule
NO_TIME_LIMIT = 0.0  # the ``time_limit`` parameter's "not given": the planner's own stop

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
        self.declare_parameter("robot_radius", ROBOT_RADIUS_M, ParameterDescriptor(
            description="robot radius in metres: obstacles are inflated by it"))
        self.declare_parameter("planner", default_planner(), ParameterDescriptor(
            description=f"planner name: {', '.join(planner_names())}"))
        self.declare_parameter("threshold", NO_THRESHOLD, ParameterDescriptor(
            description="fixed corridor probability cut-off for the cprpn planner; < 0: the "
                        "rule stored with the weights"))
        self.declare_parameter("time_limit", NO_TIME_LIMIT, ParameterDescriptor(
            description="seconds a plan may take; 0: the planner's own stop condition"))
        checked = self._check_parameters([self.get_parameter(n) for n in self._params()])
        if not checked.successful:  # a bad override given at start
            raise ConfigError(checked.reason)
        self.add_on_set_parameters_callback(self._check_parameters)

        self.planners = PlannerCache()
        self._lock = threading.Lock()
        self._map: _MapState | None = None
        self._last_query: tuple[PoseStamped, PoseStamped] | None = None
        self.last_reason: str | None = None  # why the last plan was empty (None: it was not)
        self._planner()  # build (load the network) now, not on the first request

        self.plan_pub = self.create_publisher(PathMsg, "~/plan", LATCHED)
        self.corridor_pub = self.create_publisher(OccupancyGridMsg, "~/corridor", LATCHED)
        self.create_subscription(OccupancyGridMsg, "/map", self._on_map, LATCHED,
                                 callback_group=MutuallyExclusiveCallbackGroup())
        self.create_service(GetPlan, "~/make_plan", self._on_make_plan,
                            callback_group=MutuallyExclusiveCallbackGroup())
        p = self._params()
        self.get_logger().info(f"ready: planner {p['planner']}, robot_radius {p['robot_radius']} m, "
                               f"waiting for /map")

    # ------------------------------------------------------------------ parameters
    def _params(self) -> dict:
        return {name: self.get_parameter(name).value
                for name in ("robot_radius", "planner", "threshold", "time_limit")}

    def _check_parameters(self, params) -> SetParametersResult:
        for p in params:
            v = p.value
            if p.name == "robot_radius" and not (isinstance(v, float) and math.isfinite(v) and v >= 0):
                return SetParametersResult(successful=False, reason="robot_radius must be >= 0 m")
            if p.name == "planner" and v not in planner_names():
                return SetParametersResult(successful=False, reason=f"planner must be one of "
                                           f"{', '.join(planner_names())}")
            if p.name == "threshold" and not (isinstance(v, float) and (v < 0 or 0 < v < 1)):
                return SetParametersResult(successful=False,
                                           reason="threshold must be in (0, 1), or < 0 for the "
                                                  "weights' rule")
            if p.name == "time_limit" and not (isinstance(v, float) and math.isfinite(v) and v >= 0):
                return SetParametersResult(successful=False, reason="time_limit must be >= 0 s")
        return SetParametersResult(successful=True)

    def _planner(self):
        p = self._params()
        options = {"threshold": p["threshold"]} if p["planner"] == "cprpn" and p["threshold"] >= 0 \
            else {}
        return self.planners.get(p["planner"], **options)

    # ------------------------------------------------------------------ map
    def _on_map(self, msg: OccupancyGridMsg) -> None:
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
        try:
            response.plan = self.plan(request.start, request.goal)
        except Exception as e:  # noqa: BLE001 (a planner bug must not take the node down)
            self.last_reason = f"internal error: {type(e).__name__}: {e}"
            self.get_logger().error(f"make_plan: empty path: {self.last_reason}\n"
                                    f"{traceback.format_exc()}")
            response.plan.header.frame_id = self._map.frame if self._map else DEFAULT_FRAME
        return response

    def plan(self, start: PoseStamped, goal: PoseStamped) -> PathMsg:
        """Plan start -> goal; publish and return the path (empty, with ``last_reason`` set and
        logged, when the request is bad or there is no path)."""
        with self._lock:
            state = self._map
        stamp = self.get_clock().now().to_msg()
        frame = state.frame if state is not None else DEFAULT_FRAME
        out = PathMsg()
        out.header.frame_id, out.header.stamp = frame, stamp
        region = grid = None
        problem, grid, reason = self._problem(state, start, goal)
        if problem is not None:
            result, proposal = plan_with_proposal(self._planner(), problem, self._stop())
            region = proposal.region
            if result.success:
                out = path_msg(result.path, grid, frame, stamp, goal.pose.orientation)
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
            if pose.header.frame_id not in ("", state.frame):
                return None, None, (f"{name} is in frame {pose.header.frame_id!r}, the map is in "
                                    f"{state.frame!r}")
        with self._lock:
            self._last_query = (start, goal)
        grid = self._inflated(state, float(self.get_parameter("robot_radius").value))
        xy = np.array([[start.pose.position.x, start.pose.position.y],
                       [goal.pose.position.x, goal.pose.position.y]], dtype=float)
        (sx, sy), (gx, gy) = grid.world_to_pixel(xy)
        try:
            return Problem(grid, (sx, sy), (gx, gy)), grid, None
        except CprpnError as e:
            (ax, ay), (bx, by) = xy
            return None, grid, (f"bad request: {e} (pixels; start ({ax:.3f}, {ay:.3f}) m, goal "
                                f"({bx:.3f}, {by:.3f}) m)")

    def _stop(self):
        t = float(self.get_parameter("time_limit").value)
        return time_limit(t) if t > 0 else None

    def _log_plan(self, result, grid: OccupancyGrid, region) -> None:
        rung = f", rung {result.rung}" if result.rung is not None else ""
        reg = f", region {int(region.sum())} px" if region is not None else ""
        self.get_logger().info(
            f"plan: {len(result.path)} poses, {result.length_px * grid.resolution:.2f} m, "
            f"{result.timings.get('total', 0.0) * 1e3:.0f} ms ({result.planner}{rung}{reg})")


def spin(args: list[str] | None = None, **node_kwargs) -> int:
    """Run the node until Ctrl-C / shutdown (two threads: a map may arrive while planning)."""
    from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor

    rclpy.init(args=args)
    node = None
    try:
        node = PlannerNode(**node_kwargs)
        executor = MultiThreadedExecutor(num_threads=2)
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return 0
