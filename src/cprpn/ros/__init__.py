"""``cprpn ros``: the ROS 2 planner node (the ``[ros]`` extra: rclpy and nav_msgs from PyPI).

:mod:`cprpn.ros.node` is the node ``cprpn_planner``; :mod:`cprpn.ros.convert` holds the message
conversions (imported lazily: nothing here needs rclpy until it is used).
"""
