"""ROS messages <-> cprpn types: nav_msgs/OccupancyGrid <-> OccupancyGrid, paths <-> nav_msgs/Path.

Why here and not in the node: the conversion rules are what a robot stack relies on, and tests
check them without starting DDS. ``/map`` cells are classified by ``cprpn.maps.io.ros_occupancy``
and ``apply_unknown_policy``, the rule the YAML and ``.npy`` loaders use, so a map served by
map_server plans exactly like the same map loaded from its file.

Row order: ROS stores row 0 at the origin (the bottom of the map); cprpn's row 0 is the top
(image order). Every conversion flips rows, and nothing else does.
"""
from __future__ import annotations

import array
import math

import numpy as np
from geometry_msgs.msg import PoseStamped, Quaternion
from nav_msgs.msg import OccupancyGrid as OccupancyGridMsg
from nav_msgs.msg import Path as PathMsg

from cprpn.errors import MapFormatError
from cprpn.maps.grid import OccupancyGrid
from cprpn.maps.io import YAW_TOLERANCE_RAD, apply_unknown_policy, check_origin_yaw, ros_occupancy

ROS_OCCUPIED, ROS_FREE, ROS_UNKNOWN = 100, 0, -1


def headings(xy: np.ndarray) -> np.ndarray:
    """Yaw (rad) of each point of an (N, 2) polyline facing the next point; the last point keeps
    the heading of the segment before it (0 for a single point)."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    if len(xy) < 2:
        return np.zeros(len(xy))
    d = np.diff(xy, axis=0)
    yaw = np.arctan2(d[:, 1], d[:, 0])
    return np.append(yaw, yaw[-1])


def yaw_of(q: Quaternion) -> float:
    """Rotation about z of a quaternion (roll and pitch ignored)."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def quaternion_from_yaw(yaw: float) -> Quaternion:
    return Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2.0), w=math.cos(yaw / 2.0))


def float32_decimal(value: float) -> float:
    """The shortest decimal that a float32 field holds: the message's resolution is float32, so
    map_server's 0.05 arrives as 0.05000000074505806; planning on that would put every metre
    point a few micro-pixels off the grid the map file gives."""
    return float(str(np.float32(value)))


def cells_from_msg(msg: OccupancyGridMsg) -> tuple[np.ndarray, float, tuple[float, float]]:
    """(values (H, W) int8 in cprpn row order, resolution, origin) of an OccupancyGrid message
    (a map or a costmap); MapFormatError for a rotated origin, data of the wrong size or an
    empty map."""
    info = msg.info
    w, h = int(info.width), int(info.height)
    q = info.origin.orientation
    if abs(q.x) > YAW_TOLERANCE_RAD or abs(q.y) > YAW_TOLERANCE_RAD:
        raise MapFormatError("map origin is tilted (roll/pitch): only a flat map can be planned on")
    check_origin_yaw(yaw_of(q), "OccupancyGrid message")  # the map files' rule and words
    if w < 1 or h < 1:
        raise MapFormatError(f"map is empty ({w}x{h} cells)")
    data = np.asarray(msg.data, dtype=np.int8)  # array.array('b'): read through its buffer
    if data.size != w * h:
        raise MapFormatError(f"map data has {data.size} cells, info says {w}x{h} = {w * h}")
    values = np.flipud(data.reshape(h, w))  # ROS row 0 is the bottom row
    p = info.origin.position
    return values, float32_decimal(info.resolution), (float(p.x), float(p.y))


def grid_from_msg(msg: OccupancyGridMsg, *, unknown_occupied: bool = True) -> OccupancyGrid:
    """An OccupancyGrid from a /map message; MapFormatError says why a message is refused
    (rotated origin, data of the wrong size, values outside [-1, 100], bad resolution)."""
    values, resolution, origin = cells_from_msg(msg)
    known, unknown = ros_occupancy(values, where="/map")
    occupied = apply_unknown_policy(known, unknown, unknown_occupied)
    return OccupancyGrid(occupied, resolution, origin,
                         {"format": "ros-msg", "unknown": unknown, "yaw": 0.0,
                          "frame_id": msg.header.frame_id})


def cells_msg(values: np.ndarray, grid: OccupancyGrid, frame_id: str, stamp=None) -> OccupancyGridMsg:
    """An OccupancyGrid message of int8 ``values`` (H, W) in cprpn row order, with ``grid``'s
    resolution and origin."""
    v = np.asarray(values, dtype=np.int8)
    if v.shape != grid.shape:
        raise MapFormatError(f"cell values {v.shape} do not match the map {grid.shape}")
    msg = OccupancyGridMsg()
    msg.header.frame_id = frame_id
    if stamp is not None:
        msg.header.stamp = stamp
        msg.info.map_load_time = stamp
    msg.info.resolution = float(grid.resolution)
    msg.info.width, msg.info.height = grid.width, grid.height
    msg.info.origin.position.x, msg.info.origin.position.y = grid.origin
    msg.info.origin.orientation.w = 1.0
    msg.data = array.array("b", np.flipud(v).tobytes())
    return msg


def grid_to_msg(grid: OccupancyGrid, frame_id: str = "map", stamp=None) -> OccupancyGridMsg:
    """The message map_server would publish for ``grid``: 100 occupied, 0 free, -1 where
    ``meta["unknown"]`` marks an occupied cell unknown."""
    v = np.where(grid.occupied, ROS_OCCUPIED, ROS_FREE).astype(np.int8)
    unknown = grid.meta.get("unknown")
    if isinstance(unknown, np.ndarray) and unknown.shape == grid.shape:
        v[grid.occupied & unknown.astype(bool)] = ROS_UNKNOWN
    return cells_msg(v, grid, frame_id, stamp)


def corridor_msg(region: np.ndarray, grid: OccupancyGrid, frame_id: str, stamp=None) -> OccupancyGridMsg:
    """The proposed corridor for RViz: 100 inside the region, 0 outside (the "costmap" colour
    scheme then draws the corridor over the map)."""
    return cells_msg(np.where(np.asarray(region, dtype=bool), ROS_OCCUPIED, ROS_FREE), grid,
                     frame_id, stamp)


def path_msg(path_px: np.ndarray, grid: OccupancyGrid, frame_id: str, stamp=None,
             goal_orientation: Quaternion | None = None) -> PathMsg:
    """nav_msgs/Path in map metres from an (N, 2) pixel path, one pose per point (pass it through
    :func:`cprpn.planning.smooth.densify` first for Nav2's one-cell spacing); each pose faces the
    next one (:func:`headings`) and the last takes ``goal_orientation`` (the request's) when
    given, else the heading of the last segment. Empty path -> no poses."""
    pts = np.asarray(path_px, dtype=float).reshape(-1, 2)
    xy = grid.pixel_to_world(pts) if len(pts) else np.zeros((0, 2))
    return _path(xy, headings(xy), frame_id, stamp, goal_orientation)


def pose_path_msg(poses_px: np.ndarray, grid: OccupancyGrid, frame_id: str, stamp=None) -> PathMsg:
    """nav_msgs/Path of a kinematic plan: (N, 4) [x, y, θ, direction] pixel poses (at most half
    a cell apart) in map metres, each oriented with the robot's *body* heading θ — on a reverse
    segment the robot faces away from its motion, as Nav2's Smac planner encodes it, so a
    controller reads the cusps from the orientations."""
    p = np.asarray(poses_px, dtype=float).reshape(-1, 4)
    xy = grid.pixel_to_world(p[:, :2]) if len(p) else np.zeros((0, 2))
    return _path(xy, p[:, 2], frame_id, stamp)


def _path(xy: np.ndarray, yaw: np.ndarray, frame_id: str, stamp,
          last: Quaternion | None = None) -> PathMsg:
    """A Path with one pose per (x, y) metre point facing ``yaw`` (the last one ``last`` when
    given), all sharing the header. Fields are set in place on each pose's own sub-messages:
    building a dense path is the node's main cost after planning (measured: about half the time
    of creating a Pose and a Quaternion per point)."""
    msg = PathMsg()
    msg.header.frame_id = frame_id
    if stamp is not None:
        msg.header.stamp = stamp
    header = msg.header
    half = np.asarray(yaw, dtype=float) / 2.0
    rows = np.column_stack([xy, np.sin(half), np.cos(half)]).tolist()
    out = []
    for x, y, qz, qw in rows:
        ps = PoseStamped()
        ps.header = header
        pose = ps.pose
        pos, q = pose.position, pose.orientation
        pos.x, pos.y = x, y
        q.z, q.w = qz, qw
        out.append(ps)
    if out and last is not None:
        out[-1].pose.orientation = last
    msg.poses = out
    return msg


def path_px_from_msg(msg: PathMsg, grid: OccupancyGrid) -> np.ndarray:
    """(N, 2) pixel points of a Path's poses (the inverse of :func:`path_msg`)."""
    xy = np.array([[p.pose.position.x, p.pose.position.y] for p in msg.poses], dtype=float)
    return grid.world_to_pixel(xy) if len(xy) else np.zeros((0, 2))
