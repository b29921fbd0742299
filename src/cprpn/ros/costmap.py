"""Nav2 global costmap messages (nav_msgs/OccupancyGrid with Nav2's scaling) as cprpn costmaps.

Why a module of its own: a costmap's 1-98 are traversal costs, not the occupancy percentages
of /map (:func:`cprpn.ros.convert.grid_from_msg` would call 65 and above occupied); the values'
meaning lives in :class:`cprpn.search.costmap.Costmap`.
"""
from __future__ import annotations

from nav_msgs.msg import OccupancyGrid as OccupancyGridMsg

from cprpn.ros.convert import cells_from_msg
from cprpn.search.costmap import Costmap


def costmap_from_msg(msg: OccupancyGridMsg, *, unknown_blocked: bool = True) -> Costmap:
    """A Costmap from a Nav2 costmap message; MapFormatError for values outside -1..100 (and
    for what :func:`cprpn.ros.convert.cells_from_msg` refuses)."""
    values, resolution, origin = cells_from_msg(msg)
    return Costmap(values, resolution, origin, msg.header.frame_id, unknown_blocked)
