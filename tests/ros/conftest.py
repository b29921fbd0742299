"""ROS tests: real rclpy over DDS, kept on this machine.

Every test here (and the node processes they start) runs with ROS_AUTOMATIC_DISCOVERY_RANGE=
LOCALHOST and its own ROS_DOMAIN_ID, so no DDS traffic leaves the machine and parallel ROS users
on other domains are not disturbed. Without the [ros] extra the tests skip; in CI (CI=true) a
missing rclpy is an error instead, so CI cannot pass without running them.
"""
import os
from pathlib import Path

import pytest

# a domain of the tests' own (not the shell's ROS_DOMAIN_ID, which may be a robot's);
# CPRPN_TEST_ROS_DOMAIN_ID picks another one when several people test on one machine
ROS_DOMAIN_ID = os.environ.get("CPRPN_TEST_ROS_DOMAIN_ID", "57")
os.environ["ROS_DOMAIN_ID"] = ROS_DOMAIN_ID
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"

if os.environ.get("CI", "").lower() == "true":
    try:
        import nav_msgs.srv  # noqa: F401
        import rclpy  # noqa: F401
    except ImportError as e:
        raise RuntimeError(f"CI must run the ROS tests, but {e.name} is missing: install the "
                           f"[ros] extra (see the README's test line)") from e


@pytest.fixture(scope="session")
def nav2_interfaces():
    """Build (once; cached) and activate the Nav2 action and tf2 interfaces; the node
    processes the tests start find them through CPRPN_ROS_INTERFACES."""
    pytest.importorskip("rclpy")
    from cprpn.ros import interfaces

    # cached under out/ (gitignored), by the definitions' digest: built once per checkout
    cache = Path(__file__).resolve().parents[2] / "out" / "ros-interfaces" / interfaces.digest()
    prefix = interfaces.build(cache, log=lambda line: None)
    os.environ[interfaces.ENV_DIR] = str(prefix)
    interfaces.activate(prefix)
    return prefix
