"""``cprpn ros --nav2`` on a Nav2 global costmap: the cost-aware planners keep away from walls
where the costmap says so, and no path enters a lethal or inscribed cell.

The costmap is made as Nav2's inflation layer makes one (100 lethal, 99 inscribed, a cost
decaying with the distance to the nearest obstacle, -1 unknown), from a real ROS map.
"""
import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from scipy.ndimage import distance_transform_edt

from cprpn.bench.suites import default_maps_dir
from cprpn.errors import ConfigError
from cprpn.maps.io import load_map
from cprpn.ros.convert import cells_msg, path_px_from_msg
from cprpn.ros.costmap import costmap_from_msg
from cprpn.search.astar import astar
from cprpn.search.costmap import cost_astar

from .nav2_peer import activate, running_server, to_pose_goal

SHARED_MAPS = default_maps_dir()
pytestmark = pytest.mark.skipif(SHARED_MAPS is None, reason="shared maps not found")

INSCRIBED_M, INFLATION_M, SCALING = 0.1, 0.55, 3.0
POINTS_M = [(-1.5, -0.5), (1.5, 0.5), (0.5, -1.5), (-1.8, 0.8), (0.8, 1.4), (-0.5, -1.6), (0.5, -0.5)]
QUERIES = [(a, b) for i, a in enumerate(POINTS_M) for b in POINTS_M[i + 1:]]

PARAMS = """planner_server:
  ros__parameters:
    costmap_topic: /global_costmap/costmap
    planner_plugins: ["Binary", "Costly", "Corridor", "Car"]
    Binary: {plugin: astar}
    Costly: {plugin: astar, cost_penalty: 3.0}
    Corridor: {plugin: cprpn, cost_penalty: 3.0}
    Car: {plugin: hybrid-astar, robot_model: car, turning_radius: 0.3, footprint: [0.2, 0.14],
          max_planning_time: 60.0}
"""


def nav2_costmap():
    """(values (H, W) int8 in cprpn row order, grid) as Nav2's static + inflation layers give."""
    grid = load_map(SHARED_MAPS / "ros" / "tb3_sandbox.yaml")
    unknown = grid.meta["unknown"].astype(bool) & grid.occupied
    d = distance_transform_edt(~grid.occupied) * grid.resolution
    cost = np.where(d < INFLATION_M, np.rint(98 * np.exp(-SCALING * (d - INSCRIBED_M))), 0)
    values = np.where(d <= INSCRIBED_M, 99, cost.clip(0, 98))
    values[grid.occupied] = 100
    values[unknown] = -1
    return values.astype(np.int8), grid


def test_cost_astar_without_penalty_is_astar_and_with_it_keeps_clear():
    values, grid = nav2_costmap()
    cm = costmap_from_msg(cells_msg(values, grid, "map"))
    free, cost = ~cm.blocked(), cm.cell_cost()
    (s, g) = grid.world_to_pixel(np.array(QUERIES[0]))
    assert cost_astar(free, cost, s, g, penalty=0.0).length == pytest.approx(astar(free, s, g).length)
    plain, weighed = astar(free, s, g).path, cost_astar(free, cost, s, g, penalty=3.0).path
    clear = distance_transform_edt(~cm.lethal())
    at = lambda p: clear[p[:, 1].astype(int), p[:, 0].astype(int)].min()  # noqa: E731
    assert at(weighed) > at(plain)
    with pytest.raises(ConfigError):
        cost_astar(free, cost, s, g, penalty=-1.0)


@pytest.fixture(scope="module")
def peer(nav2_interfaces, tmp_path_factory):
    values, grid = nav2_costmap()
    with running_server(tmp_path_factory.mktemp("nav2-costmap"), PARAMS) as p:
        p.costmap_pub.publish(cells_msg(values, grid, "map", p.node.get_clock().now().to_msg()))
        activate(p)
        yield p


def test_cost_aware_paths_keep_clear_and_never_cross_lethal_or_inscribed(peer):
    values, grid = nav2_costmap()
    clear_m = distance_transform_edt(values != 100) * grid.resolution
    clearance = {}
    for pid in ("Binary", "Costly", "Corridor"):
        mins = []
        for a, b in QUERIES:
            res = peer.plan(False, to_pose_goal(a, b, pid))
            assert res.error_code == 0, f"{pid} {a} -> {b}: {res.error_msg}"
            cells = np.rint(path_px_from_msg(res.path, grid)).astype(int)
            v = values[cells[:, 1], cells[:, 0]]
            assert ((v >= 0) & (v < 99)).all(), f"{pid} {a} -> {b} enters a blocked cell"
            mins.append(clear_m[cells[:, 1], cells[:, 0]].min())
        clearance[pid] = float(np.median(mins))
    assert clearance["Costly"] > clearance["Binary"], clearance
    assert clearance["Corridor"] > clearance["Binary"], clearance



def test_a_car_on_a_costmap_checks_its_footprint_against_the_lethal_cells(peer):
    """A car's own footprint is checked, so it plans on the lethal (and unknown) cells: the
    inscribed ones would inflate it twice. Its footprint never touches a lethal cell."""
    from cprpn.kinematics.validate import validate_kinematic_path
    from cprpn.ros.nav2 import planner_specs

    values, grid = nav2_costmap()
    a, b = QUERIES[0]
    res = peer.plan(False, to_pose_goal(a, b, "Car"), timeout=120)
    assert res.error_code == 0, res.error_msg
    xy = np.array([[p.pose.position.x, p.pose.position.y] for p in res.path.poses])
    px = grid.world_to_pixel(xy)
    th = np.array([np.arctan2(2 * p.pose.orientation.z * p.pose.orientation.w,
                              1 - 2 * p.pose.orientation.z ** 2) for p in res.path.poses])
    car = planner_specs({"planner_plugins": ["Car"], "Car.plugin": "hybrid-astar",
                         "Car.robot_model": "car", "Car.turning_radius": 0.3,
                         "Car.footprint": [0.2, 0.14]})["Car"].robot
    free = (values != 100) & (values != -1)
    d = np.diff(px, axis=0)  # the message has no direction: forward when moving along the heading
    ahead = np.cos(th[1:]) * d[:, 0] - np.sin(th[1:]) * d[:, 1]  # pixel y points down
    direction = np.where(ahead >= 0, 1.0, -1.0)
    poses = np.column_stack([px, th, np.r_[direction[:1], direction]])
    rep = validate_kinematic_path(free, grid.resolution, car, poses, poses[0, :3], poses[-1, :3])
    assert rep.ok, rep.reason
