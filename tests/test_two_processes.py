"""A node process stops cleanly on SIGINT (run_node's shutdown path). The interfaces' round
trips between real processes are each node's own tests (test_policy_server.py,
test_robot_nodes.py, ...)."""
import pytest
from std_srvs.srv import Trigger

from helpers.ros_harness import REPO, node_command

pytestmark = pytest.mark.ros


def test_node_process_stops_cleanly_on_sigint(launch, ros_client):
    proc = launch(node_command("gripper_driver", params=REPO / "config" / "gripper_driver.yaml"))
    ros_client.service(Trigger, "/sculpt/estop")          # up and serving
    assert proc.stop() == 0
