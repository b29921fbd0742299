"""``cprpn ros`` end to end with real rclpy: a peer node plays map_server and calls make_plan.

One ``cprpn ros`` process (the shipped network, loaded once) serves the whole module; the tests
run in file order: no map yet -> a shared ROS map -> bad requests -> a new map mid-run -> a
rotated map refused. Paths are checked with the independent validator on the inflated map.
"""
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
pytest.importorskip("nav_msgs.srv")

from nav_msgs.msg import OccupancyGrid as OccupancyGridMsg
from nav_msgs.msg import Path as PathMsg
from nav_msgs.srv import GetPlan
from rclpy.executors import SingleThreadedExecutor

from cprpn.bench.suites import default_maps_dir
from cprpn.maps.grid import OccupancyGrid
from cprpn.maps.io import load_map
from cprpn.planning.validate import validate_path
from cprpn.ros.convert import grid_to_msg, path_px_from_msg, quaternion_from_yaw
from cprpn.ros.node import LATCHED

SHARED_MAPS = default_maps_dir()
pytestmark = pytest.mark.skipif(SHARED_MAPS is None, reason="shared maps not found")

RADIUS_M = 0.1
START_M, GOAL_M = (-1.5, -0.5), (1.5, 0.5)  # free on tb3_sandbox (the README's plan example)
WALL_COL = 200                              # new map: a wall between start and goal ...
WALL_ROWS = slice(0, 215)                   # ... open below row 215
RESEND_AFTER_S = 10.0


class Peer:
    """The test's side: a latched /map publisher, a make_plan client, plan/corridor listeners."""

    def __init__(self, proc: subprocess.Popen, log) -> None:
        self.proc, self.log = proc, log
        self.context = rclpy.context.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("cprpn_test_peer", context=self.context)
        self.map_pub = self.node.create_publisher(OccupancyGridMsg, "/map", LATCHED)
        self.client = self.node.create_client(GetPlan, "/cprpn_planner/make_plan")
        self.plans: list[PathMsg] = []
        self.corridors: list[OccupancyGridMsg] = []
        self.node.create_subscription(PathMsg, "/cprpn_planner/plan", self.plans.append, LATCHED)
        self.node.create_subscription(OccupancyGridMsg, "/cprpn_planner/corridor",
                                      self.corridors.append, LATCHED)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def publish_map(self, grid: OccupancyGrid, yaw: float = 0.0) -> None:
        msg = grid_to_msg(grid, "map", self.node.get_clock().now().to_msg())
        msg.info.origin.orientation = quaternion_from_yaw(yaw)
        self.map_pub.publish(msg)

    def call(self, start_m, goal_m, frame: str = "map", timeout: float = 60.0) -> PathMsg:
        req = GetPlan.Request()
        for pose, (x, y) in ((req.start, start_m), (req.goal, goal_m)):
            pose.header.frame_id = frame
            pose.pose.position.x, pose.pose.position.y = float(x), float(y)
            pose.pose.orientation.w = 1.0
        deadline = time.monotonic() + timeout
        while True:  # make_plan is idempotent: re-send if a reply is lost while DDS matches
            fut = self.client.call_async(req)
            resend = time.monotonic() + RESEND_AFTER_S
            while not fut.done() and time.monotonic() < min(resend, deadline):
                time.sleep(0.01)
            if fut.done():
                return fut.result().plan
            self.client.remove_pending_request(fut)
            assert time.monotonic() < deadline, f"make_plan did not answer; {self.status()}"

    def status(self) -> str:
        """The node process's state and the end of its log, for failure messages."""
        return f"node exit code {self.proc.poll()}, log:\n{self.log.read_text()[-3000:]}"

    def wait_until(self, cond, timeout: float = 30.0, what: str = "condition") -> None:
        deadline = time.monotonic() + timeout
        while not cond():
            assert time.monotonic() < deadline, f"timed out waiting for {what}; {self.status()}"
            time.sleep(0.05)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)
        self.thread.join(timeout=5)


@pytest.fixture(scope="module")
def node_log(tmp_path_factory):
    """``cprpn ros`` in its own process (as a robot would run it); yields its log file."""
    log = tmp_path_factory.mktemp("ros") / "cprpn_ros.log"
    with open(log, "w") as out:
        proc = subprocess.Popen([sys.executable, "-m", "cprpn.cli", "ros", "--robot-radius",
                                 str(RADIUS_M), "--time-limit", "5"],
                                stdout=out, stderr=subprocess.STDOUT, env=os.environ.copy())
    yield proc, log
    proc.send_signal(signal.SIGINT)
    try:
        rc = proc.wait(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        pytest.fail(f"cprpn ros did not stop on SIGINT; log:\n{log.read_text()[-2000:]}")
    assert rc == 0, f"cprpn ros exited {rc}; log:\n{log.read_text()[-2000:]}"


@pytest.fixture(scope="module")
def peer(node_log):
    proc, log = node_log
    p = Peer(proc, log)
    ok = p.client.wait_for_service(timeout_sec=90)
    assert ok and proc.poll() is None, f"make_plan never appeared; log:\n{log.read_text()[-3000:]}"
    yield p
    p.close()


@pytest.fixture(scope="module")
def tb3():
    raw = load_map(SHARED_MAPS / "ros" / "tb3_sandbox.yaml")
    return raw, raw.inflate(RADIUS_M)


def assert_valid(path_msg: PathMsg, inflated: OccupancyGrid, start_m, goal_m) -> np.ndarray:
    assert path_msg.header.frame_id == "map" and len(path_msg.poses) >= 2
    # metres -> pixels adds ~1e-13 px of float noise; a path along a pixel border (legal) would
    # then seem to touch the pixel beyond it, so compare at micro-pixel precision
    px = np.round(path_px_from_msg(path_msg, inflated), 6)
    s, g = inflated.world_to_pixel(np.array([start_m, goal_m]))
    assert np.allclose(px[0], s, atol=1e-6) and np.allclose(px[-1], g, atol=1e-6)
    rep = validate_path(inflated.free, px, tuple(s), tuple(g))
    assert rep.ok, rep.reason
    return px


def test_no_map_yet_gives_an_empty_path(peer):
    assert len(peer.call(START_M, GOAL_M).poses) == 0


def test_plan_on_a_shared_ros_map(peer, tb3):
    raw, inflated = tb3
    peer.publish_map(raw)
    peer.wait_until(lambda: len(peer.call(START_M, GOAL_M).poses) > 0, what="the map to arrive")
    n_plans = len(peer.plans)
    path = peer.call(START_M, GOAL_M)
    assert_valid(path, inflated, START_M, GOAL_M)
    peer.wait_until(lambda: len(peer.plans) > n_plans, what="/cprpn_planner/plan")
    assert len(peer.plans[-1].poses) == len(path.poses)
    peer.wait_until(lambda: peer.corridors, what="/cprpn_planner/corridor")
    c = peer.corridors[-1]
    assert (c.info.width, c.info.height) == (raw.width, raw.height)
    assert 0 < sum(1 for v in c.data if v == 100) < raw.width * raw.height


def test_bad_requests_give_empty_paths(peer, tb3):
    raw, inflated = tb3
    rows, cols = np.nonzero(~inflated.free & ~raw.meta["unknown"])  # a real obstacle cell
    in_obstacle = tuple(inflated.pixel_to_world(np.array([[cols[0], rows[0]]]))[0])
    assert len(peer.call(START_M, GOAL_M, frame="odom").poses) == 0
    assert len(peer.call(START_M, (100.0, 0.0)).poses) == 0
    assert len(peer.call(in_obstacle, GOAL_M).poses) == 0
    assert len(peer.call(START_M, GOAL_M).poses) > 0  # and the node still plans


def test_new_map_mid_run_is_used_and_replanned(peer, tb3):
    raw, _ = tb3
    occ = raw.occupied.copy()
    occ[WALL_ROWS, WALL_COL - 1:WALL_COL + 2] = True
    walled = OccupancyGrid(occ, raw.resolution, raw.origin, {"unknown": raw.meta["unknown"]})
    inflated = walled.inflate(RADIUS_M)
    n_plans = len(peer.plans)
    peer.publish_map(walled)
    # the node re-plans the last query on the new map and publishes it
    peer.wait_until(lambda: len(peer.plans) > n_plans, what="the re-plan on the new map")
    replanned = assert_valid(peer.plans[-1], inflated, START_M, GOAL_M)
    assert replanned[:, 1].max() > WALL_ROWS.stop - 1  # it goes round the wall
    assert_valid(peer.call(START_M, GOAL_M), inflated, START_M, GOAL_M)


def test_rotated_map_is_refused_with_a_logged_reason(peer, tb3, node_log):
    raw, _ = tb3
    peer.publish_map(raw, yaw=0.5)
    peer.wait_until(lambda: "rotated" in node_log[1].read_text(), what="the refusal in the log")
    assert len(peer.call(START_M, GOAL_M).poses) == 0
    log = node_log[1].read_text()
    assert "no map yet" in log and "frame 'odom'" in log and "outside" in log
