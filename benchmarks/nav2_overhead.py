"""What ``cprpn ros --nav2`` adds to a plan: the action round trip against the planner's own time.

One ``cprpn ros --nav2`` process (planner ids ``cprpn`` and ``astar``) gets a ~1.7 Mpx ROS map on
``/map`` (willow-full upscaled 2.4x per axis: 1262 x 1402 px), is configured and activated as
Nav2's lifecycle manager does, and answers ComputePathToPose goals sent one after another by a
client built only from the Kilted definitions. For each seeded connected query the same planner
also runs here, warm, on the same inflated map: its ``timings["total"]`` is the planner's own
time. Printed per planner: medians of the round trip (send goal -> result) and of the planner's
time, and the median and p90 of the per-query difference (the server's overhead: DDS, the
action protocol, densifying, the message).

    ROS_DOMAIN_ID=58 python benchmarks/nav2_overhead.py --queries 30

Needs the [ros] extra and the built interfaces (``cprpn ros-interfaces build``; built here if
missing). ROS traffic stays on this machine (LOCALHOST discovery; ROS_DOMAIN_ID defaults to 58).
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("ROS_DOMAIN_ID", "58")
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

from cprpn.bench.suites import default_maps_dir  # noqa: E402
from cprpn.maps.grid import OccupancyGrid  # noqa: E402
from cprpn.maps.io import load_map  # noqa: E402
from cprpn.ros import interfaces  # noqa: E402

RADIUS_M = 0.1
SCALE = 2.4
PLANNERS = ("cprpn", "astar")
PARAMS = f"""planner_server:
  ros__parameters:
    planner_plugins: {list(PLANNERS)}
    cprpn: {{plugin: cprpn, robot_radius: {RADIUS_M}, max_planning_time: 30.0}}
    astar: {{plugin: astar, robot_radius: {RADIUS_M}, max_planning_time: 30.0}}
"""


def big_map() -> OccupancyGrid:
    """willow-full upscaled SCALE x per axis (nearest cell): the same building, ~1.7 Mpx."""
    g = load_map(Path(default_maps_dir()) / "ros" / "willow-full.yaml")
    h, w = int(g.height * SCALE), int(g.width * SCALE)
    rows = (np.arange(h) / SCALE).astype(int)
    cols = (np.arange(w) / SCALE).astype(int)
    unknown = g.meta.get("unknown")
    meta = {"unknown": unknown[np.ix_(rows, cols)]} if isinstance(unknown, np.ndarray) else {}
    return OccupancyGrid(g.occupied[np.ix_(rows, cols)], g.resolution / SCALE, g.origin, meta)


def queries(inflated: OccupancyGrid, n: int, seed: int) -> list[tuple[tuple, tuple]]:
    """``n`` seeded start/goal pairs (metres) in the largest free component, >= 1/4 map apart."""
    from scipy.ndimage import label

    lab, _ = label(inflated.free, structure=np.ones((3, 3)))
    big = np.argmax(np.bincount(lab.ravel())[1:]) + 1
    rows, cols = np.nonzero(lab == big)
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        i, j = rng.integers(len(rows), size=2)
        a, b = np.array([cols[i], rows[i]], float), np.array([cols[j], rows[j]], float)
        if np.linalg.norm(a - b) >= min(inflated.shape) / 4:
            (sa, sb) = inflated.pixel_to_world(np.array([a, b]))
            out.append((tuple(sa), tuple(sb)))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--queries", type=int, default=30)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--planners", nargs="+", default=list(PLANNERS), choices=PLANNERS)
    args = ap.parse_args()
    interfaces.activate(interfaces.build())

    import rclpy
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState
    from nav2_msgs.action import ComputePathToPose
    from nav_msgs.msg import OccupancyGrid as OccupancyGridMsg
    from rclpy.action import ActionClient
    from rclpy.executors import MultiThreadedExecutor

    from cprpn.planning.problem import Problem
    from cprpn.planning.service import PlannerCache
    from cprpn.ros.convert import grid_to_msg
    from cprpn.ros.nav2 import NODE_NAME
    from cprpn.ros.node import LATCHED

    grid = big_map()
    inflated = grid.inflate(RADIUS_M)
    pairs = queries(inflated, args.queries, args.seed)
    print(f"map: willow-full x{SCALE} = {grid.width}x{grid.height} = {grid.width * grid.height / 1e6:.2f} Mpx, "
          f"{grid.resolution:.4f} m/px; {len(pairs)} queries; ROS_DOMAIN_ID {os.environ['ROS_DOMAIN_ID']}")

    tmp = Path(tempfile.mkdtemp(prefix="cprpn-nav2-bench-"))
    (tmp / "nav2.yaml").write_text(PARAMS)
    log = open(tmp / "server.log", "w")
    proc = subprocess.Popen([sys.executable, "-m", "cprpn.cli", "ros", "--nav2", "--params-file",
                             str(tmp / "nav2.yaml")], stdout=log, stderr=subprocess.STDOUT)
    rclpy.init()
    node = rclpy.create_node("cprpn_nav2_bench")
    ex = MultiThreadedExecutor(num_threads=2)
    ex.add_node(node)
    threading.Thread(target=ex.spin, daemon=True).start()
    try:
        map_pub = node.create_publisher(OccupancyGridMsg, "/map", LATCHED)
        map_pub.publish(grid_to_msg(grid, "map", node.get_clock().now().to_msg()))
        change = node.create_client(ChangeState, f"{NODE_NAME}/change_state")
        if not change.wait_for_service(timeout_sec=120):
            raise SystemExit(f"server did not come up; see {tmp / 'server.log'}")
        for tid in (Transition.TRANSITION_CONFIGURE, Transition.TRANSITION_ACTIVATE):
            fut = change.call_async(ChangeState.Request(transition=Transition(id=tid)))
            while not fut.done():
                time.sleep(0.01)
            assert fut.result().success, (tmp / "server.log").read_text()[-2000:]
        client = ActionClient(node, ComputePathToPose, "compute_path_to_pose")
        client.wait_for_server(timeout_sec=60)
        time.sleep(2.0)  # the latched map reaches the server (and is converted) before we time it
        cache = PlannerCache()
        for name in args.planners:
            planner = cache.get(name)
            trips, own, server = [], [], []
            for k, (a, b) in enumerate([pairs[0], *pairs]):  # the first one warms up, not counted
                goal = ComputePathToPose.Goal(planner_id=name, use_start=True)
                for pose, (x, y) in ((goal.start, a), (goal.goal, b)):
                    pose.header.frame_id = "map"
                    pose.pose.position.x, pose.pose.position.y = float(x), float(y)
                    pose.pose.orientation.w = 1.0
                t0 = time.perf_counter()
                gfut = client.send_goal_async(goal)
                while not gfut.done():
                    time.sleep(0.0005)
                rfut = gfut.result().get_result_async()
                while not rfut.done():
                    time.sleep(0.0005)
                trip = time.perf_counter() - t0
                res = rfut.result().result
                assert res.error_code == 0, res.error_msg
                (sx, sy), (gx, gy) = inflated.world_to_pixel(np.array([a, b]))
                mine = planner.solve(Problem(inflated, (sx, sy), (gx, gy)))
                if k > 0:
                    trips.append(trip)
                    own.append(mine.timings["total"])
                    server.append(res.planning_time.sec + res.planning_time.nanosec * 1e-9)
            diff = sorted(t - o for t, o in zip(trips, own))
            print(f"{name:6s} round trip median {statistics.median(trips) * 1e3:7.1f} ms | planner "
                  f"timings['total'] median {statistics.median(own) * 1e3:7.1f} ms | overhead median "
                  f"{statistics.median(diff) * 1e3:6.1f} ms, p90 {diff[int(0.9 * (len(diff) - 1))] * 1e3:6.1f} ms"
                  f" | server planning_time median {statistics.median(server) * 1e3:7.1f} ms")
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
        log.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
