"""``cprpn ros``: run the ROS 2 planner node ``cprpn_planner`` (needs the ``[ros]`` extra)."""
from __future__ import annotations

import argparse
import math
import os

from cprpn.errors import ConfigError

# Discovery stays on this machine unless the user asks for more (ROS's own default is SUBNET).
DEFAULT_DISCOVERY_RANGE = "LOCALHOST"


# cprpn.planning.region_rule.THRESHOLD_RANGE_TEXT, not imported here: it costs a second of --help
THRESHOLD_RANGE_TEXT = "[0, 1]"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "ros", help="run the ROS 2 planner node (nav_msgs/GetPlan on /map)",
        description="Start node cprpn_planner: subscribes /map (transient local), serves "
                    "/cprpn_planner/make_plan (nav_msgs/srv/GetPlan), publishes "
                    "/cprpn_planner/plan and /cprpn_planner/corridor. Options set the node's "
                    "parameters (robot_radius, planner, threshold, time_limit, robot_model, turning_radius, footprint); anything after "
                    "--ros-args goes to ROS. ROS_AUTOMATIC_DISCOVERY_RANGE defaults to "
                    f"{DEFAULT_DISCOVERY_RANGE} when unset. SIGINT (Ctrl-C) and SIGTERM (docker "
                    "stop, systemd, ros2 launch) stop the node within about a second, a running "
                    "plan included. Exit status 130 after SIGINT, 143 after SIGTERM (128 + the "
                    "signal; systemd: SuccessExitStatus=143), 1 when the [ros] extra is missing "
                    "or an option or a parameter is bad (one line).")
    p.add_argument("--robot-radius", type=float, help="parameter robot_radius in metres")
    p.add_argument("--planner", help="parameter planner (a planner name, default cprpn)")
    p.add_argument("--threshold", type=float,
                   help=f"parameter threshold: fixed cut-off in {THRESHOLD_RANGE_TEXT} for cprpn "
                        f"(default: the weights' rule)")
    p.add_argument("--time-limit", type=float, help="parameter time_limit in seconds")
    p.add_argument("--robot", choices=["holonomic", "car", "dubins"],
                   help="parameter robot_model: car (Reeds-Shepp) or dubins plans poses with the request's "
                        "orientations (default planner then cprpn-hybrid)")
    p.add_argument("--turning-radius", type=float, help="parameter turning_radius in metres (car, dubins)")
    p.add_argument("--footprint", metavar="L,W[,OFFSET]",
                   help="parameter footprint: an oriented rectangle in metres (car, dubins)")
    p.add_argument("--ros-args", dest="ros_args", nargs=argparse.REMAINDER, default=None,
                   help="arguments for ROS (e.g. --ros-args -r __ns:=/robot1)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from cprpn.maps.grid import check_robot_radius
    from cprpn.planning.region_rule import check_threshold
    from cprpn.planning.registry import planner_names

    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", DEFAULT_DISCOVERY_RANGE)
    overrides = {}
    if args.robot_radius is not None:
        overrides["robot_radius"] = check_robot_radius(args.robot_radius, "--robot-radius")
    if args.threshold is not None:
        overrides["threshold"] = check_threshold(args.threshold, "--threshold")
    if args.time_limit is not None:
        if not (math.isfinite(args.time_limit) and args.time_limit >= 0):
            raise ConfigError(f"--time-limit must be a number of seconds >= 0, got {args.time_limit}")
        overrides["time_limit"] = float(args.time_limit)
    if args.robot is not None:
        overrides["robot_model"] = args.robot
    if args.turning_radius is not None:
        overrides["turning_radius"] = args.turning_radius  # checked by the node's own rule below
    if args.footprint is not None:
        from cprpn.cli.plan_cmd import parse_footprint

        overrides["footprint"] = list(parse_footprint(args.footprint))
    if args.planner is not None:
        if args.planner not in planner_names():
            raise ConfigError(f"unknown planner {args.planner!r}; choose one of: "
                              f"{', '.join(planner_names())}")
        overrides["planner"] = args.planner
    try:
        from rclpy.parameter import Parameter

        from cprpn.ros.node import check_parameter, spin
    except ImportError as e:
        raise ConfigError(f"cprpn ros needs the [ros] extra ({e.name} is missing): "
                          f"pip install 'cprpn[ros]'") from None
    for name in ("robot_model", "turning_radius", "footprint"):
        if name in overrides:
            overrides[name] = check_parameter(name, overrides[name])
    ros_args = ["--ros-args", *args.ros_args] if args.ros_args is not None else None
    params = [Parameter(k, value=v) for k, v in overrides.items()]
    return spin(ros_args, parameter_overrides=params)
