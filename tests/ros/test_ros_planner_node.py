"""``cprpn ros`` end to end with real rclpy: a peer node plays map_server and calls make_plan.

One ``cprpn ros`` process (the shipped network, loaded once) serves the whole module; the tests
run in file order: no map yet -> a shared ROS map -> bad requests -> a new map mid-run -> a long
warehouse route -> a rotated map refused. Paths are checked with the independent validator on
the inflated map, and as Nav2 expects them (poses at most one cell apart, each facing the next).
Start-up and stopping (integer parameters, SIGTERM, exit codes) have their own short processes.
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
from cprpn.ros.convert import grid_to_msg, path_px_from_msg, quaternion_from_yaw, yaw_of
from cprpn.ros.node import LATCHED

SHARED_MAPS = default_maps_dir()
pytestmark = pytest.mark.skipif(SHARED_MAPS is None, reason="shared maps not found")

RADIUS_M = 0.1
START_M, GOAL_M = (-1.5, -0.5), (1.5, 0.5)  # free on tb3_sandbox (the README's plan example)
WALL_COL = 200                              # new map: a wall between start and goal ...
WALL_ROWS = slice(0, 215)                   # ... open below row 215
RESEND_AFTER_S = 10.0
STOP_WITHIN_S = 5.0  # a signal stops the node in about a second (~1.4 s here, mostly teardown)


class Peer:
    """The test's side: a latched /map publisher, a make_plan client, plan/corridor listeners."""

    def __init__(self, proc: subprocess.Popen, log, ns: str = "") -> None:
        """``ns``: the namespace the node runs in (``own_namespace``), "" for the root."""
        self.proc, self.log = proc, log
        self.context = rclpy.context.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("cprpn_test_peer", namespace=ns or "/", context=self.context)
        self.map_pub = self.node.create_publisher(OccupancyGridMsg, f"{ns}/map", LATCHED)
        self.client = self.node.create_client(GetPlan, f"{ns}/cprpn_planner/make_plan")
        self.plans: list[PathMsg] = []
        self.corridors: list[OccupancyGridMsg] = []
        self.node.create_subscription(PathMsg, f"{ns}/cprpn_planner/plan", self.plans.append,
                                      LATCHED)
        self.node.create_subscription(OccupancyGridMsg, f"{ns}/cprpn_planner/corridor",
                                      self.corridors.append, LATCHED)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def publish_map(self, grid: OccupancyGrid, yaw: float = 0.0) -> None:
        msg = grid_to_msg(grid, "map", self.node.get_clock().now().to_msg())
        msg.info.origin.orientation = quaternion_from_yaw(yaw)
        self.map_pub.publish(msg)

    def call(self, start_m, goal_m, frame: str = "map", timeout: float = 60.0, yaws=(0.0, 0.0)) -> PathMsg:
        req = GetPlan.Request()
        for pose, (x, y), yaw in ((req.start, start_m, yaws[0]), (req.goal, goal_m, yaws[1])):
            pose.header.frame_id = frame
            pose.pose.position.x, pose.pose.position.y = float(x), float(y)
            pose.pose.orientation = quaternion_from_yaw(yaw)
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


def own_namespace(ns: str) -> list[str]:
    """ROS arguments that put a node, its /map included, in namespace ``ns``: the module's node
    (and its latched maps) still run while the start/stop tests start their own."""
    return ["-r", f"__ns:={ns}", "-r", f"/map:={ns}/map"]


def start_node(log, *args: str) -> subprocess.Popen:
    with open(log, "w") as out:
        return subprocess.Popen([sys.executable, "-m", "cprpn.cli", "ros", *args],
                                stdout=out, stderr=subprocess.STDOUT, env=os.environ.copy())


def wait_for_log(proc: subprocess.Popen, log, words: str, timeout: float = 90.0) -> None:
    deadline = time.monotonic() + timeout
    while words not in log.read_text():
        assert proc.poll() is None, f"cprpn ros exited {proc.returncode}; log:\n{log.read_text()}"
        assert time.monotonic() < deadline, f"no {words!r} in the log:\n{log.read_text()}"
        time.sleep(0.05)


def stop_node(proc: subprocess.Popen, log, sig: int) -> tuple[int, float]:
    """Send ``sig``; (exit code, seconds it took), failing when it takes over STOP_WITHIN_S."""
    t0 = time.monotonic()
    proc.send_signal(sig)
    try:
        rc = proc.wait(timeout=STOP_WITHIN_S)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        pytest.fail(f"cprpn ros still ran {STOP_WITHIN_S} s after {signal.Signals(sig).name}; "
                    f"log:\n{log.read_text()[-2000:]}")
    return rc, time.monotonic() - t0


@pytest.fixture(scope="module")
def node_log(tmp_path_factory):
    """``cprpn ros`` in its own process (as a robot would run it); yields its log file. The
    time limit is given as an integer ROS parameter (``-p time_limit:=5``), as people write it."""
    log = tmp_path_factory.mktemp("ros") / "cprpn_ros.log"
    proc = start_node(log, "--planner", "cprpn", "--robot-radius", str(RADIUS_M), "--ros-args", "-p", "time_limit:=5")
    yield proc, log
    rc, _ = stop_node(proc, log, signal.SIGINT)
    text = log.read_text()
    assert rc == 130, f"cprpn ros exited {rc} after SIGINT (the README says 130); log:\n{text[-2000:]}"
    assert "Traceback" not in text, text[-3000:]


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


def assert_nav2_spacing(path_msg: PathMsg, resolution: float) -> None:
    """Poses at most one map cell apart, each facing the next (as Nav2's planners answer)."""
    xy = np.array([[p.pose.position.x, p.pose.position.y] for p in path_msg.poses])
    steps = np.diff(xy, axis=0)
    assert np.hypot(*steps.T).max() <= resolution * (1 + 1e-6), "poses more than a cell apart"
    yaws = np.array([yaw_of(p.pose.orientation) for p in path_msg.poses[:-1]])
    assert np.allclose(np.cos(yaws), steps[:, 0] / np.hypot(*steps.T), atol=1e-6)
    assert np.allclose(np.sin(yaws), steps[:, 1] / np.hypot(*steps.T), atol=1e-6)


def assert_valid(path_msg: PathMsg, inflated: OccupancyGrid, start_m, goal_m) -> np.ndarray:
    assert path_msg.header.frame_id == "map" and len(path_msg.poses) >= 2
    assert_nav2_spacing(path_msg, inflated.resolution)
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
    corridor = np.flipud(np.asarray(c.data, dtype=np.int8).reshape(raw.height, raw.width)) == 100
    assert 0 < corridor.sum() < raw.width * raw.height
    assert not (corridor & ~inflated.free).any()  # the corridor searched: free cells only


def test_bad_requests_give_empty_paths(peer, tb3):
    raw, inflated = tb3
    rows, cols = np.nonzero(~inflated.free & ~raw.meta["unknown"])  # a real obstacle cell
    in_obstacle = tuple(inflated.pixel_to_world(np.array([[cols[0], rows[0]]]))[0])
    assert len(peer.call(START_M, GOAL_M, frame="odom").poses) == 0
    assert len(peer.call(START_M, GOAL_M, frame="").poses) == 0  # refused, not taken as "map"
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


def test_long_route_is_answered_with_a_pose_per_cell(peer):
    """A 45 m warehouse aisle (1000 x 120 cells of 5 cm, a shelf to go round): the planner's
    path has a few corners, the GetPlan answer a pose per cell, each facing the next."""
    occ = np.zeros((120, 1000), bool)  # the map's edge is the aisle's wall
    occ[20:100, 480:520] = True  # a shelf across the middle of the aisle
    aisle = OccupancyGrid(occ, 0.05, (0.0, 0.0))
    start_m, goal_m = (3.0, 3.0), (48.0, 3.0)
    peer.publish_map(aisle)
    peer.wait_until(lambda: "1000x120" in peer.log.read_text(), what="the warehouse map")
    path = peer.call(start_m, goal_m)
    px = assert_valid(path, aisle.inflate(RADIUS_M), start_m, goal_m)
    assert len(path.poses) >= 900  # 45 m at 5 cm, and more round the shelf
    assert yaw_of(path.poses[-1].pose.orientation) == pytest.approx(0.0)  # the goal's (w = 1)
    assert np.abs(px[:, 1] - px[0, 1]).max() > 20  # it went round the shelf


def test_rotated_map_is_refused_with_a_logged_reason(peer, tb3, node_log):
    raw, _ = tb3
    peer.publish_map(raw, yaw=0.5)
    peer.wait_until(lambda: "rotated" in node_log[1].read_text(), what="the refusal in the log")
    assert len(peer.call(START_M, GOAL_M).poses) == 0
    log = node_log[1].read_text()
    assert "no map yet" in log and "frame 'odom'" in log and "outside" in log
    assert "empty frame_id" in log


def test_integer_parameters_and_sigterm(tmp_path):
    """``-p robot_radius:=1 -p time_limit:=2`` (integers for double parameters) start the node;
    SIGTERM (docker stop, systemd, ros2 launch) stops it promptly with 143, no traceback."""
    log = tmp_path / "ros.log"
    proc = start_node(log, "--ros-args", "-p", "robot_radius:=1", "-p", "time_limit:=2",
                      *own_namespace("/int_params"))
    wait_for_log(proc, log, "ready")
    assert "robot_radius 1 m" in log.read_text()
    rc, took = stop_node(proc, log, signal.SIGTERM)
    assert rc == 143, log.read_text()
    assert "Traceback" not in log.read_text() and "SIGTERM: stopping" in log.read_text()


def test_sigterm_during_a_long_plan_stops_at_once(tmp_path, tb3):
    """A plan that would run 60 s (RRT* improving until its time limit) does not hold the node:
    SIGTERM mid-plan stops it within seconds (today's bug: it waited for the whole plan)."""
    raw, _ = tb3
    log = tmp_path / "ros.log"
    ns = "/long_plan"
    proc = start_node(log, "--planner", "rrtstar", "--time-limit", "60", "--ros-args",
                      *own_namespace(ns))
    p = Peer(proc, log, ns)
    try:
        assert p.client.wait_for_service(timeout_sec=90), p.status()
        p.publish_map(raw)
        p.wait_until(lambda: "/map: 384x384" in log.read_text(), what="the map")
        req = GetPlan.Request()
        for pose, (x, y) in ((req.start, START_M), (req.goal, GOAL_M)):
            pose.header.frame_id = "map"
            pose.pose.position.x, pose.pose.position.y = x, y
        p.client.call_async(req)
        time.sleep(2.0)  # the plan is running now (60 s of RRT*)
        rc, took = stop_node(proc, log, signal.SIGTERM)
    finally:
        if proc.poll() is None:
            proc.kill()
        p.close()
    assert rc == 143 and "Traceback" not in log.read_text(), log.read_text()
    assert "abandoned" in log.read_text()


def test_bad_parameter_is_one_line(tmp_path):
    r = subprocess.run([sys.executable, "-m", "cprpn.cli", "ros", "--ros-args", "-p",
                        "robot_radius:=abc", *own_namespace("/bad_param")], capture_output=True,
                       text=True, timeout=120, env=os.environ.copy())
    assert r.returncode == 1, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert lines == ["cprpn ros: error: robot_radius must be a number of metres in [0, 10], "
                     "got 'abc'"], r.stderr


def test_a_car_plan_with_headings_passes_the_kinematic_checker(tmp_path, tb3):
    """``cprpn ros --robot car``: GetPlan's orientations are the start and goal headings, the
    answer's poses carry the body heading (facing away from the motion on reverse segments) and
    the path passes the independent kinematic checker on the real map."""
    from cprpn.kinematics.robot import Footprint, Robot
    from cprpn.kinematics.validate import validate_kinematic_path

    raw, _ = tb3
    log = tmp_path / "ros.log"
    ns = "/car"
    proc = start_node(log, "--robot", "car", "--turning-radius", "0.3", "--footprint", "0.3,0.2",
                      "--planner", "hybrid-astar", "--time-limit", "20", "--ros-args", *own_namespace(ns))
    p = Peer(proc, log, ns)
    try:
        assert p.client.wait_for_service(timeout_sec=90), p.status()
        p.publish_map(raw)
        p.wait_until(lambda: "/map: 384x384" in log.read_text(), what="the map")
        yaws = (0.0, np.pi / 2)
        path = p.call(START_M, GOAL_M, yaws=yaws)
    finally:
        rc, _ = stop_node(proc, log, signal.SIGINT)
        p.close()
    assert len(path.poses) > 2, log.read_text()[-2000:]
    xy = np.array([[q.pose.position.x, q.pose.position.y] for q in path.poses])
    th = np.array([yaw_of(q.pose.orientation) for q in path.poses])
    px = raw.world_to_pixel(xy)
    steps = np.diff(px, axis=0)
    # direction of each step from the motion against the body heading (pixels: (cos, -sin))
    along = steps[:, 0] * np.cos(th[1:]) - steps[:, 1] * np.sin(th[1:])
    direction = np.concatenate([[1.0], np.where(along >= 0, 1.0, -1.0)])
    direction[0] = direction[1]
    poses = np.column_stack([px, th, direction])
    robot = Robot("car", 0.3, Footprint.rectangle(0.3, 0.2))
    s, g = raw.world_to_pixel(np.array([START_M, GOAL_M]))
    rep = validate_kinematic_path(raw.free, raw.resolution, robot, poses, (*s, yaws[0]), (*g, yaws[1]))
    assert rep.ok, rep.reason
    assert rc == 130 and "Traceback" not in log.read_text()
