"""The test's side of ``cprpn ros --nav2``: lifecycle manager, map_server, TF broadcaster and
planner client in one node, built only from the Kilted definitions (as Nav2's are)."""
import os
import subprocess
import sys
import threading
import time
from contextlib import contextmanager

import rclpy
from geometry_msgs.msg import PoseStamped, TransformStamped
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from nav_msgs.msg import OccupancyGrid as OccupancyGridMsg
from nav_msgs.msg import Path as PathMsg
from rclpy.executors import MultiThreadedExecutor

from cprpn.ros.convert import quaternion_from_yaw
from cprpn.ros.node import LATCHED


class Nav2Peer:
    """Lifecycle manager, map_server, TF broadcaster and planner client in one node."""

    def __init__(self, proc, log) -> None:
        from nav2_msgs.action import ComputePathThroughPoses, ComputePathToPose
        from rclpy.action import ActionClient
        from tf2_msgs.msg import TFMessage

        self.proc, self.log = proc, log
        self.context = rclpy.context.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("cprpn_nav2_test_peer", context=self.context)
        self.map_pub = self.node.create_publisher(OccupancyGridMsg, "/map", LATCHED)
        self.costmap_pub = self.node.create_publisher(OccupancyGridMsg, "/global_costmap/costmap",
                                                      LATCHED)
        self.tf_static = self.node.create_publisher(TFMessage, "/tf_static", LATCHED)
        self.to_pose = ActionClient(self.node, ComputePathToPose, "compute_path_to_pose")
        self.through = ActionClient(self.node, ComputePathThroughPoses, "compute_path_through_poses")
        self.change = self.node.create_client(ChangeState, "planner_server/change_state")
        self.get = self.node.create_client(GetState, "planner_server/get_state")
        self.plans: list[PathMsg] = []
        self.node.create_subscription(PathMsg, "plan", self.plans.append, 10)
        self.executor = MultiThreadedExecutor(num_threads=2, context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def status(self) -> str:
        return f"server exit code {self.proc.poll()}, log:\n{self.log.read_text()[-3000:]}"

    def wait(self, fut, timeout: float = 60.0):
        deadline = time.monotonic() + timeout
        while not fut.done():
            assert time.monotonic() < deadline, f"no answer; {self.status()}"
            time.sleep(0.005)
        return fut.result()

    def transition(self, tid: int) -> bool:
        assert self.change.wait_for_service(timeout_sec=60), self.status()
        return self.wait(self.change.call_async(ChangeState.Request(transition=Transition(id=tid)))).success

    def state(self) -> int:
        assert self.get.wait_for_service(timeout_sec=60), self.status()
        return self.wait(self.get.call_async(GetState.Request())).current_state.id

    def publish_tf(self, parent: str, child: str, x: float, y: float, yaw: float) -> None:
        from tf2_msgs.msg import TFMessage

        t = TransformStamped()
        t.header.frame_id, t.child_frame_id = parent, child
        t.header.stamp = self.node.get_clock().now().to_msg()
        t.transform.translation.x, t.transform.translation.y = float(x), float(y)
        t.transform.rotation = quaternion_from_yaw(yaw)
        self.tf_static.publish(TFMessage(transforms=[t]))

    def send(self, through: bool, goal, timeout: float = 60.0):
        """(goal handle, result future) once the server accepted ``goal``."""
        client = self.through if through else self.to_pose
        assert client.wait_for_server(timeout_sec=60), self.status()
        handle = self.wait(client.send_goal_async(goal), timeout)
        assert handle.accepted, f"goal rejected; {self.status()}"
        return handle, handle.get_result_async()

    def plan(self, through: bool, goal, timeout: float = 60.0):
        _, fut = self.send(through, goal, timeout)
        return self.wait(fut, timeout).result

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)
        self.thread.join(timeout=5)


@contextmanager
def running_server(tmp, params: str):
    """A ``cprpn ros --nav2`` process with ``params`` as its parameters file, and its peer."""
    path, log = tmp / "nav2.yaml", tmp / "server.log"
    path.write_text(params)
    with open(log, "w") as out:
        proc = subprocess.Popen([sys.executable, "-m", "cprpn.cli", "ros", "--nav2", "--params-file",
                                 str(path)], stdout=out, stderr=subprocess.STDOUT, env=os.environ.copy())
    p = Nav2Peer(proc, log)
    try:
        yield p
    finally:
        p.close()
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def activate(peer: "Nav2Peer") -> None:
    """Configure and activate, as Nav2's lifecycle manager does at start."""
    assert peer.transition(Transition.TRANSITION_CONFIGURE), peer.status()
    assert peer.transition(Transition.TRANSITION_ACTIVATE), peer.status()


def pose(x: float, y: float, yaw: float = 0.0, frame: str = "map") -> PoseStamped:
    p = PoseStamped()
    p.header.frame_id = frame
    p.pose.position.x, p.pose.position.y = float(x), float(y)
    p.pose.orientation = quaternion_from_yaw(yaw)
    return p


def to_pose_goal(start, goal, planner_id: str = "", use_start: bool = True, yaws=(0.0, 0.0)):
    from nav2_msgs.action import ComputePathToPose

    return ComputePathToPose.Goal(start=pose(*start, yaws[0]), goal=pose(*goal, yaws[1]),
                                  planner_id=planner_id, use_start=use_start)


def through_goal(start, goals, planner_id: str = "", use_start: bool = True):
    from nav2_msgs.action import ComputePathThroughPoses
    from nav_msgs.msg import Goals

    return ComputePathThroughPoses.Goal(start=pose(*start), goals=Goals(goals=[pose(*g) for g in goals]),
                                        planner_id=planner_id, use_start=use_start)


class until:
    """A future-like that is done once ``cond()`` holds (for :meth:`Nav2Peer.wait`)."""

    def __init__(self, cond) -> None:
        self.cond = cond

    def done(self) -> bool:
        return self.cond()

    def result(self):
        return None
