"""nav_msgs <-> cprpn conversions: the same cells, origin and rules as the map file loaders."""
import math
import re

import numpy as np
import pytest

pytest.importorskip("rclpy")
pytest.importorskip("nav_msgs.msg")

from nav_msgs.msg import OccupancyGrid as OccupancyGridMsg

from cprpn.bench.suites import default_maps_dir
from cprpn.errors import MapFormatError
from cprpn.maps.io import load_map
from cprpn.errors import ConfigError
from cprpn.ros.convert import (
    corridor_msg,
    grid_from_msg,
    grid_to_msg,
    path_msg,
    path_px_from_msg,
    quaternion_from_yaw,
    yaw_of,
)
from cprpn.planning.smooth import densify
from cprpn.ros.node import check_parameter

SHARED_MAPS = default_maps_dir()


def _msg(values_top_first: np.ndarray, resolution=0.05, origin=(0.0, 0.0), yaw=0.0):
    h, w = values_top_first.shape
    m = OccupancyGridMsg()
    m.header.frame_id = "map"
    m.info.width, m.info.height, m.info.resolution = w, h, resolution
    m.info.origin.position.x, m.info.origin.position.y = origin
    m.info.origin.orientation = quaternion_from_yaw(yaw)
    m.data = np.flipud(values_top_first).astype(np.int8).ravel().tolist()  # ROS: bottom row first
    return m


def test_message_cells_follow_the_loader_rule(tmp_path):
    """Every ROS value -1..100 classifies as the .npy loader of the same values does (thresholds
    0.65 / 0.196, unknown occupied), rows flipped from ROS order, origin from the message."""
    rng = np.random.default_rng(3)
    values = rng.integers(-1, 101, size=(23, 31)).astype(np.int8)
    values[0, :] = np.arange(-1, 30)  # values around both thresholds, in the top row
    np.save(tmp_path / "ros.npy", values.astype(np.int16))
    ref = load_map(tmp_path / "ros.npy")
    g = grid_from_msg(_msg(values, 0.1, (-2.0, 3.5)))
    assert np.array_equal(g.occupied, ref.occupied)
    assert np.array_equal(g.meta["unknown"], ref.meta["unknown"])
    assert g.resolution == 0.1 and g.origin == (-2.0, 3.5)  # float32 0.1 read back as 0.1
    # the top-left cell of the picture is the far corner from the origin
    assert g.pixel_to_world(np.array([[0, 0]]))[0] == pytest.approx([-2.0 + 0.05, 3.5 + 22.5 * 0.1])


@pytest.mark.skipif(SHARED_MAPS is None, reason="shared maps not found")
def test_map_server_round_trip_of_a_shared_map():
    grid = load_map(SHARED_MAPS / "ros" / "tb3_sandbox.yaml")
    back = grid_from_msg(grid_to_msg(grid))
    assert np.array_equal(back.occupied, grid.occupied)
    assert np.array_equal(back.meta["unknown"], grid.meta["unknown"])
    assert back.origin == grid.origin and back.resolution == grid.resolution


@pytest.mark.parametrize("mutate, words", [
    (lambda m: setattr(m.info.origin, "orientation", quaternion_from_yaw(0.3)),
     "the map origin is rotated (yaw 0.3 rad)"),  # maps.io.check_origin_yaw: the files' words
    (lambda m: setattr(m.info, "width", 5), "cells"),
    (lambda m: setattr(m.info, "resolution", 0.0), "resolution"),
    (lambda m: setattr(m, "data", [101] * 12), "[-1, 100]"),
])
def test_bad_messages_are_refused_with_a_reason(mutate, words):
    m = _msg(np.zeros((3, 4), np.int8))
    mutate(m)
    with pytest.raises(MapFormatError, match=re.escape(words)):
        grid_from_msg(m)


def test_path_and_corridor_messages():
    grid = grid_from_msg(_msg(np.zeros((10, 20), np.int8), 0.5, (1.0, -1.0)))
    path = np.array([[0.0, 9.0], [5.0, 9.0], [5.0, 4.0]])
    msg = path_msg(path, grid, "map", goal_orientation=quaternion_from_yaw(1.0))
    assert [p.header.frame_id for p in msg.poses] == ["map"] * 3
    assert np.allclose(path_px_from_msg(msg, grid), path)
    assert msg.poses[0].pose.position.x == pytest.approx(1.25)  # pixel centre 0 -> origin + 0.5 px
    yaw0 = 2 * math.atan2(msg.poses[0].pose.orientation.z, msg.poses[0].pose.orientation.w)
    yaw1 = 2 * math.atan2(msg.poses[1].pose.orientation.z, msg.poses[1].pose.orientation.w)
    assert yaw0 == pytest.approx(0.0) and yaw1 == pytest.approx(math.pi / 2)  # +x, then up (+y)
    assert msg.poses[2].pose.orientation.z == pytest.approx(math.sin(0.5))
    region = np.zeros((10, 20), bool)
    region[2:4, 3:9] = True
    c = corridor_msg(region, grid, "map")
    back = grid_from_msg(c)
    assert np.array_equal(back.occupied, region) and back.origin == grid.origin


def test_dense_path_message_faces_the_next_pose():
    """Nav2's convention: each pose faces the next one; the last one has the goal's heading."""
    grid = grid_from_msg(_msg(np.zeros((100, 900), np.int8), 0.05, (0.0, 0.0)))
    sparse = np.array([[10.0, 50.0], [870.0, 50.0], [870.0, 40.0]])
    msg = path_msg(densify(sparse), grid, "map", goal_orientation=quaternion_from_yaw(-1.0))
    xy = np.array([[p.pose.position.x, p.pose.position.y] for p in msg.poses])
    assert len(msg.poses) == 860 + 10 + 1
    assert np.hypot(*np.diff(xy, axis=0).T).max() <= grid.resolution + 1e-9
    yaws = np.array([yaw_of(p.pose.orientation) for p in msg.poses])
    want = np.arctan2(*np.diff(xy, axis=0).T[::-1])
    assert np.allclose(yaws[:-1], want)
    assert yaws[0] == pytest.approx(0.0) and yaws[-2] == pytest.approx(math.pi / 2)  # +x, then up
    assert yaws[-1] == pytest.approx(-1.0)  # the goal's orientation
    last = path_msg(densify(sparse), grid, "map").poses[-1]  # no goal orientation: keep heading
    assert yaw_of(last.pose.orientation) == pytest.approx(math.pi / 2)


@pytest.mark.parametrize("name, value, want", [
    ("robot_radius", 1, 1.0),      # -p robot_radius:=1: an INTEGER parameter is a ROS habit
    ("robot_radius", 0.25, 0.25),
    ("time_limit", 2, 2.0),
    ("time_limit", 0, 0.0),
    ("threshold", 0, 0.0),
    ("threshold", 1, 1.0),
    ("threshold", -1, -1.0),       # the weights' rule
    ("planner", "astar", "astar"),
])
def test_node_parameters_accept_integers(name, value, want):
    got = check_parameter(name, value)
    assert got == want and type(got) is type(want)


@pytest.mark.parametrize("name, value, words", [
    ("robot_radius", "abc", "robot_radius must be a number of metres in [0, 10]"),
    ("robot_radius", True, "robot_radius"),
    ("robot_radius", 11, "[0, 10]"),
    ("robot_radius", -0.5, "[0, 10]"),
    ("time_limit", -1, "time_limit"),
    ("time_limit", "2", "time_limit"),
    ("threshold", 2, "threshold must be a number in [0, 1]"),
    ("threshold", "0.5", "threshold"),
    ("threshold", float("nan"), "threshold"),
    ("planner", "nope", "planner must be one of"),
])
def test_node_parameters_refuse_bad_values_in_one_line(name, value, words):
    with pytest.raises(ConfigError) as e:
        check_parameter(name, value)
    assert words in str(e.value) and "\n" not in str(e.value)
