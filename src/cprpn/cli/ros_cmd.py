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
    p.add_argument("--nav2", action="store_true",
                   help="run a Nav2 planner server instead: lifecycle node planner_server serving "
                        "the compute_path_to_pose and compute_path_through_poses actions (needs "
                        "`cprpn ros-interfaces build` once; docs/nav2.md)")
    p.add_argument("--params-file", metavar="YAML",
                   help="with --nav2: a Nav2-style parameters file (planner_server: ros__parameters: "
                        "planner_plugins, <id>.plugin, ...)")
    p.add_argument("--ros-args", dest="ros_args", nargs=argparse.REMAINDER, default=None,
                   help="arguments for ROS (e.g. --ros-args -r __ns:=/robot1)")
    p.set_defaults(func=run)

    i = sub.add_parser(
        "ros-interfaces", help="build the ROS interfaces `cprpn ros --nav2` needs (nav2_msgs, tf2_msgs)",
        description="Generate Nav2 Kilted's ComputePathToPose and ComputePathThroughPoses actions "
                    "and tf2_msgs/TFMessage from cprpn's own definitions with the ROS 2 interface "
                    "generators of the [ros] extra (cmake and a C/C++ compiler needed; about 30-90 s "
                    "once). The result goes to $CPRPN_ROS_INTERFACES, else "
                    "~/.cache/cprpn/ros-interfaces/<digest of the definitions>, where "
                    "`cprpn ros --nav2` finds it.")
    i.add_argument("action", choices=["build", "path"],
                   help="build: generate (kept when already built); path: print the folder and "
                        "whether it is built")
    i.add_argument("--prefix", help="install folder (default: see above)")
    i.add_argument("--force", action="store_true", help="rebuild even when already built")
    i.add_argument("--jobs", type=int, help="parallel compile jobs (default: all cores)")
    i.set_defaults(func=run_interfaces)


def run_interfaces(args: argparse.Namespace) -> int:
    from pathlib import Path

    try:
        from cprpn.ros import interfaces
    except ImportError as e:
        raise ConfigError(f"cprpn ros-interfaces needs the [ros] extra ({e.name} is missing): "
                          f"pip install 'cprpn[ros]'") from None
    prefix = Path(args.prefix) if args.prefix else interfaces.default_prefix()
    if args.action == "path":
        print(f"{prefix} ({'built' if interfaces.is_built(prefix) else 'not built'})")
        return 0
    if args.jobs is not None and args.jobs < 1:
        raise ConfigError(f"--jobs must be >= 1, got {args.jobs}")
    interfaces.build(prefix, jobs=args.jobs, force=args.force)
    return 0


def _run_nav2(args: argparse.Namespace) -> int:
    given = [f"--{n.replace('_', '-')}" for n in ("robot_radius", "planner", "threshold", "time_limit",
                                                   "robot", "turning_radius", "footprint")
             if getattr(args, n) is not None]
    if given:
        raise ConfigError(f"--nav2 takes its planners from --params-file, not {', '.join(given)} "
                          f"(docs/nav2.md)")
    ros_args = list(args.ros_args or [])
    if args.params_file is not None:
        from pathlib import Path

        if not Path(args.params_file).is_file():
            raise ConfigError(f"--params-file {args.params_file}: no such file")
        ros_args = ["--params-file", args.params_file, *ros_args]
    try:
        from cprpn.ros import interfaces

        interfaces.activate()
        from cprpn.ros.nav2 import Nav2PlannerServer
        from cprpn.ros.node import spin
    except ImportError as e:
        raise ConfigError(f"cprpn ros --nav2 needs the [ros] extra and the built interfaces ({e.name} "
                          f"is missing): pip install 'cprpn[ros]' && cprpn ros-interfaces build") from None
    return spin(["--ros-args", *ros_args] if ros_args else None, node_class=Nav2PlannerServer)


def run(args: argparse.Namespace) -> int:
    from cprpn.maps.grid import check_robot_radius
    from cprpn.planning.region_rule import check_threshold
    from cprpn.planning.registry import planner_names

    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", DEFAULT_DISCOVERY_RANGE)
    if args.nav2:
        return _run_nav2(args)
    if args.params_file is not None:
        raise ConfigError("--params-file applies to --nav2 (the GetPlan node takes options or "
                          "--ros-args -p name:=value)")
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
