"""The generated Nav2 actions carry Nav2 Kilted's type hashes, so a real Nav2 stack (its
behaviour tree, BasicNavigator) talks to ``cprpn ros --nav2``: a field that differs in name,
type or order changes the hash."""
import pytest

pytest.importorskip("rclpy")

# from Nav2 Kilted's own definitions (nav2_msgs 1.4.2), as its generator writes them
KILTED = {
    "nav2_msgs/action/ComputePathToPose":
        "RIHS01_b11d50c914791956069419b8f4ad441e3c66fcfbd9461f8e87110b77dc6febe9",
    "nav2_msgs/action/ComputePathToPose_Goal":
        "RIHS01_9b2a136db06950716ad4a46b9d01bb628703cad155650c0b8233fb6a2f2783fa",
    "nav2_msgs/action/ComputePathToPose_Result":
        "RIHS01_7178b0d4da2f4d4243f3b95db1051384e4fdd2226a14518f04547b13cdfa0253",
    "nav2_msgs/action/ComputePathThroughPoses":
        "RIHS01_938bb3fbebc5dc9fde6be247d2700763eedccfd0f49d3f21fafee418ec9213e9",
    "nav2_msgs/action/ComputePathThroughPoses_Goal":
        "RIHS01_a71ea25248d84e4c3badd7b343904581d935d238282fda677e26d102f73a7b8e",
    "nav2_msgs/action/ComputePathThroughPoses_Result":
        "RIHS01_9b1b12c2ed2f27b2a8e4a657b944180b3ce4cdb6798f4d0eefd9a5b739f233a6",
}


def test_generated_type_hashes_equal_kilteds(nav2_interfaces):
    from cprpn.ros.interfaces import type_hashes

    got = type_hashes(nav2_interfaces)
    assert {k: got.get(k) for k in KILTED} == KILTED


def test_error_codes_are_nav2s(nav2_interfaces):
    from nav2_msgs.action import ComputePathThroughPoses, ComputePathToPose

    names = ["UNKNOWN", "INVALID_PLANNER", "TF_ERROR", "START_OUTSIDE_MAP", "GOAL_OUTSIDE_MAP",
             "START_OCCUPIED", "GOAL_OCCUPIED", "TIMEOUT", "NO_VALID_PATH"]
    for action, base in ((ComputePathToPose, 200), (ComputePathThroughPoses, 300)):
        assert action.Result.NONE == 0
        assert [getattr(action.Result, n) for n in names] == list(range(base, base + 9))
    assert ComputePathThroughPoses.Result.NO_VIAPOINTS_GIVEN == 309


def test_built_interfaces_are_kept(nav2_interfaces):
    """A second build with the same definitions reuses the first (CI and the node's start)."""
    from cprpn.ros.interfaces import build

    lines = []
    assert build(nav2_interfaces, log=lines.append) == nav2_interfaces
    assert lines == [f"interfaces already built in {nav2_interfaces}"]
