"""The Nav2 server's parts that need no DDS: the planners a Nav2 parameters file configures, the
TF chain behind ``use_start: false``, costmap scaling, and one-line refusals of bad input."""
import math
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("rclpy")

from geometry_msgs.msg import TransformStamped

from cprpn.errors import ConfigError, MapFormatError
from cprpn.maps.grid import OccupancyGrid
from cprpn.ros.convert import cells_msg, quaternion_from_yaw
from cprpn.ros.costmap import costmap_from_msg
from cprpn.ros.nav2 import planner_specs, unused_parameters
from cprpn.ros.tf import TfBuffer


def test_planner_ids_map_to_cprpn_planners_in_order():
    specs = planner_specs({"planner_plugins": ["GridBased", "Navfn", "Car"],
                           "GridBased.plugin": "cprpn", "GridBased.robot_radius": 0.2,
                           "Navfn.plugin": "nav2_navfn_planner::NavfnPlanner",
                           "Car.plugin": "cprpn-hybrid", "Car.turning_radius": 0.5,
                           "Car.footprint": [0.4, 0.3], "Car.max_planning_time": 2})
    assert list(specs) == ["GridBased", "Navfn", "Car"]  # the first is the default
    assert specs["GridBased"].planner == "cprpn" and specs["GridBased"].robot_radius == 0.2
    assert specs["Navfn"].planner == "astar"
    car = specs["Car"]
    assert car.robot.model == "car" and car.max_planning_time == 2.0
    assert planner_specs({})["GridBased"].planner == "cprpn"  # Nav2's default id


def test_parameters_only_nav2s_plugins_read_are_named_not_refused():
    params = {"planner_plugins": ["GridBased"], "GridBased.plugin": "nav2_navfn_planner::NavfnPlanner",
              "GridBased.tolerance": 0.5, "GridBased.robot_radius": 0.2, "expected_planner_frequency": 1.0,
              "use_sim_time": False, "costmap_topic": "", "qos_overrides./tf.subscription.depth": 10}
    specs = planner_specs(params)
    assert unused_parameters(params, specs, on_costmap=False) == ["GridBased.tolerance",
                                                                  "expected_planner_frequency"]
    # on a costmap the inscribed cells are the inflation: the radius is not read
    assert "GridBased.robot_radius" in unused_parameters(params, specs, on_costmap=True)


@pytest.mark.parametrize("params, words", [
    ({"planner_plugins": ["A"], "A.plugin": "nav2_foo::Bar"}, "A.plugin must be"),
    ({"planner_plugins": ["A"], "A.plugin": "astar", "A.robot_model": "car"}, "kinematic planner"),
    ({"planner_plugins": ["A"], "A.plugin": "hybrid-astar", "A.robot_model": "holonomic"},
     "set A.robot_model"),
    ({"planner_plugins": ["A"], "A.max_planning_time": -1.0}, "A.max_planning_time"),
    ({"planner_plugins": ["A", "A"]}, "distinct"),
    ({"planner_plugins": ["A"], "A.plugin": "rrtstar", "A.cost_penalty": 2.0},
     "A.cost_penalty applies to the planners cprpn, auto, cprpn-rrtstar, astar"),
    ({"planner_plugins": ["A"], "A.plugin": "astar", "A.cost_penalty": -1.0},
     "A.cost_penalty must be a number >= 0"),
])
def test_bad_planner_entries_are_refused_in_one_line(params, words):
    with pytest.raises(ConfigError) as e:
        planner_specs(params)
    assert words in str(e.value) and "\n" not in str(e.value)


def _tf(parent, child, x, y, yaw):
    t = TransformStamped()
    t.header.frame_id, t.child_frame_id = parent, child
    t.transform.translation.x, t.transform.translation.y = x, y
    t.transform.rotation = quaternion_from_yaw(yaw)
    return t


class _Msg:
    def __init__(self, *transforms):
        self.transforms = list(transforms)


def test_tf_chain_gives_the_robot_pose_in_the_map():
    tf = TfBuffer()
    tf.add(_Msg(_tf("map", "odom", 1.0, 2.0, math.pi / 2)), static=True)
    tf.add(_Msg(_tf("odom", "base_link", 1.0, 0.0, 0.25)))
    x, y, yaw = tf.pose2d("map", "base_link")
    assert (x, y, yaw) == pytest.approx((1.0, 3.0, math.pi / 2 + 0.25))
    with pytest.raises(LookupError, match="no transform"):
        tf.pose2d("map", "laser")


def test_costmap_scaling_blocks_lethal_inscribed_and_unknown():
    values = np.array([[0, 1, 98, 99, 100, -1]], np.int8)
    grid = OccupancyGrid(np.zeros((1, 6), bool), 0.05, (0.0, 0.0))
    cm = costmap_from_msg(cells_msg(values, grid, "map"))
    assert cm.blocked().tolist() == [[False, False, False, True, True, True]]
    assert cm.cell_cost()[0, :3].tolist() == pytest.approx([0.0, 1 / 98, 1.0])
    msg = cells_msg(values, grid, "map")
    msg.data[0] = -5
    with pytest.raises(MapFormatError, match="outside -1..100"):
        costmap_from_msg(msg)


@pytest.mark.parametrize("args, words", [
    (["--nav2", "--planner", "astar"], "takes its planners from --params-file"),
    (["--nav2", "--params-file", "/nonexistent/nav2.yaml"], "no such file"),
    (["--params-file", "x.yaml"], "--params-file applies to --nav2"),
])
def test_bad_nav2_options_exit_1_with_one_line(args, words):
    p = subprocess.run([sys.executable, "-m", "cprpn.cli", "ros", *args], capture_output=True,
                       text=True, timeout=120)
    assert p.returncode == 1
    assert words in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr
