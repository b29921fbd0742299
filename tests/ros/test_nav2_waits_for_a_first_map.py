"""A request that comes before any map or costmap: ``cprpn ros --nav2`` waits for one up to
``costmap_update_timeout``, as Nav2's planner server waits for its costmap, then answers TIMEOUT
naming the topic (its own module: one planner_server on the test domain at a time)."""
import time

import pytest

pytest.importorskip("rclpy")

from .nav2_peer import activate, running_server, to_pose_goal

PARAMS = """planner_server:
  ros__parameters:
    costmap_topic: /no_costmap_here
    costmap_update_timeout: 0.3
    planner_plugins: ["GridBased"]
    GridBased: {plugin: astar}
"""


def test_a_request_before_any_costmap_waits_then_times_out(nav2_interfaces, tmp_path):
    with running_server(tmp_path, PARAMS) as p:
        activate(p)
        t0 = time.perf_counter()
        res = p.plan(False, to_pose_goal((0.0, 0.0), (1.0, 1.0)))
        waited = time.perf_counter() - t0
    assert res.error_code == 207, res.error_msg
    assert "costmap_update_timeout 0.3 s" in res.error_msg and "/no_costmap_here" in res.error_msg
    assert 0.3 <= waited < 5.0
