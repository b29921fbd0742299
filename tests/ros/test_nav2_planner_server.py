"""``cprpn ros --nav2`` end to end, as Nav2 drives it: a peer built only from the Kilted action
definitions plays the lifecycle manager, map_server, TF and the behaviour tree.

One server process serves the module; the tests run in file order: the lifecycle up (configure,
activate), paths for both actions on a real ROS map, each error code, a cancel, a car, then the
lifecycle down (deactivate, cleanup, shutdown) in Nav2's order.
"""
import time

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from lifecycle_msgs.msg import State, Transition

from cprpn.bench.suites import default_maps_dir
from cprpn.maps.grid import OccupancyGrid
from cprpn.maps.io import load_map
from cprpn.planning.validate import validate_path
from cprpn.ros.convert import grid_to_msg, path_px_from_msg, yaw_of

from .nav2_peer import until, running_server, through_goal, to_pose_goal

SHARED_MAPS = default_maps_dir()
pytestmark = pytest.mark.skipif(SHARED_MAPS is None, reason="shared maps not found")

RADIUS_M = 0.1
START_M, GOAL_M = (-1.5, -0.5), (1.5, 0.5)   # free on tb3_sandbox
VIA_M = [(1.5, 0.5), (0.8, 1.4), (-1.8, 0.8)]  # three goals, free and connected
POCKET_M = (0.5, -1.5)                         # free, walled off below (a ring drawn around it)
PILLAR_M = (0.0, 0.0)                          # an obstacle
OUTSIDE_M = (25.0, 0.0)                        # off the 19.2 m map
CANCEL_WITHIN_S = 0.1

PARAMS = f"""planner_server:
  ros__parameters:
    planner_plugins: ["GridBased", "Exact", "Car", "Hurried", "Endless"]
    GridBased:
      plugin: cprpn
      robot_radius: {RADIUS_M}
    Exact:
      plugin: "nav2_navfn_planner::NavfnPlanner"
      robot_radius: {RADIUS_M}
    Car:
      plugin: cprpn-hybrid
      robot_model: car
      turning_radius: 0.3
      footprint: [0.2, 0.14]
      max_planning_time: 60.0
    Hurried:
      plugin: rrtstar
      max_planning_time: 0.000001
    Endless:
      plugin: rrtstar
      max_planning_time: 0.0
"""


def sandbox_with_pocket() -> OccupancyGrid:
    """tb3_sandbox with a closed ring of wall around POCKET_M: a free goal no path reaches."""
    grid = load_map(SHARED_MAPS / "ros" / "tb3_sandbox.yaml")
    (cx, cy), = grid.world_to_pixel(np.array([POCKET_M]))
    rows, cols = np.mgrid[:grid.height, :grid.width]
    d = np.hypot(cols - cx, rows - cy) * grid.resolution
    occ = grid.occupied | ((d >= 0.25) & (d <= 0.35))
    return OccupancyGrid(occ, grid.resolution, grid.origin, dict(grid.meta))


@pytest.fixture(scope="module")
def grid():
    return sandbox_with_pocket()


@pytest.fixture(scope="module")
def peer(nav2_interfaces, tmp_path_factory, grid):
    with running_server(tmp_path_factory.mktemp("nav2"), PARAMS) as p:
        p.map_pub.publish(grid_to_msg(grid, "map", p.node.get_clock().now().to_msg()))
        yield p


def check_dense(result, grid: OccupancyGrid, ends_m) -> np.ndarray:
    """The path is valid on the inflated map, starts and ends where asked, poses <= 1 cell apart
    (Nav2's spacing), in the map frame; returns its pixel points."""
    assert result.error_code == 0, result.error_msg
    path = result.path
    assert path.header.frame_id == "map" and all(p.header.frame_id == "map" for p in path.poses)
    px = path_px_from_msg(path, grid)
    assert len(px) >= 2
    rep = validate_path(grid.inflate(RADIUS_M).free, px, tuple(px[0]), tuple(px[-1]), tol=1e-3)
    assert rep.ok, rep
    steps = np.linalg.norm(np.diff(px, axis=0), axis=1)
    assert steps.max() <= 1.0 + 1e-6
    xy = np.array([[p.pose.position.x, p.pose.position.y] for p in path.poses])
    for end in ends_m:
        assert np.min(np.linalg.norm(xy - np.array(end), axis=1)) < grid.resolution
    assert np.allclose(xy[0], ends_m[0], atol=grid.resolution)
    assert np.allclose(xy[-1], ends_m[-1], atol=grid.resolution)
    t = result.planning_time
    assert 0 < t.sec + t.nanosec * 1e-9 < 60
    return px


def test_lifecycle_up_in_nav2s_order(peer):
    assert peer.state() == State.PRIMARY_STATE_UNCONFIGURED
    assert peer.transition(Transition.TRANSITION_CONFIGURE), peer.status()
    assert peer.state() == State.PRIMARY_STATE_INACTIVE
    assert peer.transition(Transition.TRANSITION_ACTIVATE), peer.status()
    assert peer.state() == State.PRIMARY_STATE_ACTIVE


def test_path_to_pose_is_dense_and_valid(peer, grid):
    for planner_id in ("", "GridBased", "Exact"):
        res = peer.plan(False, to_pose_goal(START_M, GOAL_M, planner_id, yaws=(0.0, 1.0)))
        check_dense(res, grid, [START_M, GOAL_M])
        poses = res.path.poses
        assert yaw_of(poses[-1].pose.orientation) == pytest.approx(1.0)  # the goal's orientation
        a, b = poses[0].pose.position, poses[1].pose.position  # others face the next pose
        assert yaw_of(poses[0].pose.orientation) == pytest.approx(np.arctan2(b.y - a.y, b.x - a.x), abs=1e-6)
    peer.wait(until(lambda: len(peer.plans) >= 3))  # and each was published on plan
    assert len(peer.plans[-1].poses) == len(res.path.poses)


def test_path_through_three_poses_visits_each_in_order(peer, grid):
    res = peer.plan(True, through_goal(START_M, VIA_M))
    px = check_dense(res, grid, [START_M, *VIA_M])
    xy = grid.pixel_to_world(px)
    order = [int(np.argmin(np.linalg.norm(xy - np.array(v), axis=1))) for v in VIA_M]
    assert order == sorted(order) and order[-1] == len(xy) - 1


@pytest.mark.parametrize("ends, kw, code, words", [
    ((START_M, GOAL_M), {"planner_id": "NoSuchPlanner"}, 201, "NoSuchPlanner"),
    ((OUTSIDE_M, GOAL_M), {}, 203, "outside"),
    ((START_M, OUTSIDE_M), {}, 204, "outside"),
    ((PILLAR_M, GOAL_M), {}, 205, "obstacle"),
    ((START_M, PILLAR_M), {}, 206, "obstacle"),
    ((START_M, GOAL_M), {"planner_id": "Hurried"}, 207, "max_planning_time"),
    ((START_M, POCKET_M), {"planner_id": "Exact"}, 208, "no path"),
    ((START_M, GOAL_M), {"use_start": False}, 202, "robot pose"),
], ids=["invalid_planner", "start_outside", "goal_outside", "start_occupied", "goal_occupied",
        "timeout", "no_valid_path", "tf_error"])
def test_to_pose_error_codes(peer, ends, kw, code, words):
    res = peer.plan(False, to_pose_goal(*ends, **kw))
    assert res.error_code == code, res.error_msg
    assert words in res.error_msg and len(res.path.poses) == 0


@pytest.mark.parametrize("goals, code", [
    ([], 309), ([VIA_M[0], PILLAR_M], 306), ([VIA_M[0], OUTSIDE_M], 304), ([VIA_M[0], POCKET_M], 308),
], ids=["no_viapoints", "goal_occupied", "goal_outside", "no_valid_path"])
def test_through_poses_error_codes(peer, goals, code):
    res = peer.plan(True, through_goal(START_M, goals, "Exact"))
    assert res.error_code == code, res.error_msg
    res = peer.plan(True, through_goal(START_M, [VIA_M[0]], "Nope"))
    assert res.error_code == 301


def test_use_start_false_takes_the_robot_pose_from_tf(peer, grid):
    peer.publish_tf("map", "odom", 1.0, 0.0, 0.0)
    peer.publish_tf("odom", "base_link", START_M[0] - 1.0, START_M[1], 0.5)
    deadline = time.monotonic() + 10
    while True:  # the server sees /tf_static a moment later
        res = peer.plan(False, to_pose_goal(OUTSIDE_M, GOAL_M, use_start=False))
        if res.error_code != 202 or time.monotonic() > deadline:
            break
        time.sleep(0.1)
    check_dense(res, grid, [START_M, GOAL_M])
    # a pose in another frame goes through TF too
    res = peer.plan(False, to_pose_goal(START_M, GOAL_M))
    res2 = peer.plan(False, ComputePathToPoseIn("odom", START_M, GOAL_M))
    check_dense(res2, grid, [START_M, GOAL_M])
    assert len(res2.path.poses) == len(res.path.poses)


def ComputePathToPoseIn(frame: str, start, goal):
    """A goal whose poses are given in ``frame`` (map = odom + (1, 0))."""
    g = to_pose_goal(start, goal)
    for p in (g.start, g.goal):
        p.header.frame_id = frame
        p.pose.position.x -= 1.0
    return g


def test_cancel_is_honoured_within_100_ms(peer):
    handle, fut = peer.send(False, to_pose_goal(START_M, GOAL_M, "Endless"))
    time.sleep(0.5)  # it is planning (RRT* without a time limit improves for ever)
    assert not fut.done(), peer.status()
    t0 = time.perf_counter()
    peer.wait(handle.cancel_goal_async())
    res = peer.wait(fut)
    took = time.perf_counter() - t0
    from action_msgs.msg import GoalStatus

    assert res.status == GoalStatus.STATUS_CANCELED
    assert took < CANCEL_WITHIN_S, f"cancel took {took * 1e3:.0f} ms"


def test_car_path_carries_body_headings(peer):
    grid0 = sandbox_with_pocket()
    res = peer.plan(False, to_pose_goal(START_M, GOAL_M, "Car", yaws=(0.0, 0.0)), timeout=120)
    assert res.error_code == 0, res.error_msg
    poses = res.path.poses
    assert yaw_of(poses[0].pose.orientation) == pytest.approx(0.0, abs=1e-6)
    assert yaw_of(poses[-1].pose.orientation) == pytest.approx(0.0, abs=1e-6)
    xy = np.array([[p.pose.position.x, p.pose.position.y] for p in poses])
    assert np.linalg.norm(np.diff(xy, axis=0), axis=1).max() <= grid0.resolution + 1e-6


def test_lifecycle_down_in_nav2s_order(peer):
    assert peer.transition(Transition.TRANSITION_DEACTIVATE), peer.status()
    assert peer.state() == State.PRIMARY_STATE_INACTIVE
    client = peer.to_pose
    handle = peer.wait(client.send_goal_async(to_pose_goal(START_M, GOAL_M)))
    assert not handle.accepted  # inactive: goals are rejected
    assert peer.transition(Transition.TRANSITION_CLEANUP), peer.status()
    assert peer.state() == State.PRIMARY_STATE_UNCONFIGURED
    assert peer.transition(Transition.TRANSITION_UNCONFIGURED_SHUTDOWN), peer.status()
    assert peer.state() == State.PRIMARY_STATE_FINALIZED
