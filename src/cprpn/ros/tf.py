"""A minimal TF buffer: the latest transform of every frame from /tf and /tf_static.

Why not tf2_ros: there is no tf2 wheel. A planner needs one question answered, "where is frame
B in frame A now", and Nav2's planner server answers it with the latest transform too; this
keeps the latest of each edge and composes the chain (no interpolation in time).
"""
from __future__ import annotations

import math
import threading

import numpy as np


def _matrix(t, q) -> np.ndarray:
    """4x4 homogeneous matrix of a translation (x, y, z) and a quaternion (x, y, z, w)."""
    x, y, z, w = q
    n = math.sqrt(x * x + y * y + z * z + w * w) or 1.0
    x, y, z, w = x / n, y / n, z / n, w / n
    m = np.eye(4)
    m[:3, :3] = [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                 [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                 [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]
    m[:3, 3] = t
    return m


class TfBuffer:
    """Edges child -> (parent, matrix parent_T_child), the latest message of each winning."""

    def __init__(self) -> None:
        self._edges: dict[str, tuple[str, np.ndarray]] = {}
        self._lock = threading.Lock()

    def add(self, msg, static: bool = False) -> None:
        """Take a tf2_msgs/TFMessage (``static`` only documents where it came from: the latest
        transform of a frame wins either way)."""
        with self._lock:
            for ts in msg.transforms:
                tr, rot = ts.transform.translation, ts.transform.rotation
                self._edges[ts.child_frame_id.lstrip("/")] = (
                    ts.header.frame_id.lstrip("/"),
                    _matrix((tr.x, tr.y, tr.z), (rot.x, rot.y, rot.z, rot.w)))

    def _to_root(self, frame: str) -> tuple[str, np.ndarray]:
        m = np.eye(4)
        seen = {frame}
        while frame in self._edges:
            parent, edge = self._edges[frame]
            m = edge @ m
            frame = parent
            if frame in seen:
                raise LookupError(f"TF has a loop at frame {frame!r}")
            seen.add(frame)
        return frame, m

    def lookup(self, target: str, source: str) -> np.ndarray:
        """target_T_source (4x4); LookupError when the frames are not connected."""
        with self._lock:
            root_s, ms = self._to_root(source)
            root_t, mt = self._to_root(target)
        if root_s != root_t:
            known = sorted(set(self._edges) | {p for p, _ in self._edges.values()})
            raise LookupError(f"no transform from {target!r} to {source!r} (known frames: "
                              f"{', '.join(known) or 'none: nothing on /tf or /tf_static'})")
        return np.linalg.inv(mt) @ ms

    def pose2d(self, target: str, source: str) -> tuple[float, float, float]:
        """(x, y, yaw) of ``source``'s origin in ``target``."""
        m = self.lookup(target, source)
        return float(m[0, 3]), float(m[1, 3]), math.atan2(m[1, 0], m[0, 0])
