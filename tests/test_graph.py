"""The whole cell graph in separate processes: sculpting in the voxel sim, and a recorded
episode replayed through fake_hardware (replay) + cloud_fusion + the loop."""

import numpy as np
import pytest

from helpers.cell_graph import collect_states, launch_graph, sculpt
from helpers.ros_harness import REPO
from sculpt_msgs_py.point_cloud2 import cloud_to_arrays
from sculpt_core.metrics import chamfer
from sculpt_robot.bag import episode_states

pytestmark = pytest.mark.ros
FIXTURE = REPO / "tests" / "fixtures" / "replay_x"


def _latched(ros_client, msg_type, topic):
    from rclpy.qos import DurabilityPolicy, QoSProfile
    heard = []
    ros_client.node.create_subscription(
        msg_type, topic, heard.append,
        QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))
    return heard


def test_whole_graph_sculpts_in_the_voxel_sim_and_refuses_an_unknown_goal(launch, ros_client):
    from sensor_msgs.msg import PointCloud2
    from visualization_msgs.msg import MarkerArray
    from sculpt_core.goals import load_goal
    from sculpt_msgs_py.markers import marker_grasps
    launch_graph(launch, ["-p", "camera_rate:=2.0"])
    result, feedback = sculpt(ros_client, "pyramid", 2)
    assert not result.success and "unknown goal_name 'pyramid'" in result.message
    seen = collect_states(ros_client)
    result, feedback = sculpt(ros_client, "x", 3)
    assert result.success, result.message
    assert result.grasps_executed == 3 and [f.grasp_index for f in feedback] == [1, 2, 3]
    assert all(0 < f.chamfer < 0.05 for f in feedback)
    assert 0 < result.chamfer < 0.05 and 0 < result.emd < 0.05 and result.hausdorff > 0
    # A fresh capture after every grasp (start + 3), not one cloud re-sent. (Comparing the CDs
    # after grasps 1 and 3 was flaky: the heuristic's wide squeezes can leave them within
    # 0.05 mm; that a squeeze changes the clay is test_sim's.)
    ros_client.wait_for(lambda: len(seen) >= 4, 10, "a state after each grasp")
    assert not any(np.array_equal(a, b) for a, b in zip(seen, seen[1:]))
    # for viewers, latched (a late subscriber still gets them): the goal, the executed grasps
    goals = _latched(ros_client, PointCloud2, "/sculpt/goal_cloud")
    executed = _latched(ros_client, MarkerArray, "/sculpt/executed_grasps")
    ros_client.wait_for(lambda: goals and executed, 10, "the latched goal and grasps")
    xyz = cloud_to_arrays(goals[-1]).xyz
    np.testing.assert_allclose(xyz, load_goal("x"), atol=1e-6)
    assert goals[-1].header.frame_id == "panda_link0"
    drawn = marker_grasps(executed[-1])
    assert len(drawn) == 3 and executed[-1].markers[1].header.frame_id == "panda_link0"
    assert all(0.52 <= g[0] <= 0.68 and 0.004 <= g[4] <= 0.08 for g in drawn)


def test_recorded_episode_replays_through_the_graph(launch, ros_client):
    states, _ = episode_states(FIXTURE, [f"/cam{i}/cam{i}/depth/color/points"
                                         for i in range(1, 5)])
    recorded = [cloud_to_arrays(s["fused"], False).xyz for s in states]
    assert len(recorded) == 3
    # A generous camera timeout: each state must be fused from all four recorded cameras, also
    # when the loaded CI cores deliver the 2 Hz replay streams late.
    launch_graph(launch, ["-p", "mode:=replay", "-p", f"bag:={FIXTURE}"],
                 cloud_fusion=["-p", "camera_timeout:=5.0"])
    seen = collect_states(ros_client)
    result, feedback = sculpt(ros_client, "x", 2)
    assert result.success and result.grasps_executed == 2, result.message
    ros_client.wait_for(lambda: len(seen) >= 3, 10, "three captured states")
    # Each captured state is the recorded one (fusion re-run on the recorded camera clouds:
    # only the downsampling draws differ).
    for got, want in zip(seen[-3:], recorded):
        assert chamfer(got, want) < 0.004
    assert chamfer(recorded[0], recorded[2]) > 0.004        # and the states do differ
