"""sculpt_msgs service and action round trips between two real processes over DDS."""
import sys
from pathlib import Path

import numpy as np
import pytest
from sculpt_msgs.action import ExecuteGrasp
from sculpt_msgs.srv import PredictGrasps

from sculpt_msgs_py.grasp import grasp_to_vector, vector_to_grasp
from sculpt_msgs_py.point_cloud2 import arrays_to_cloud

pytestmark = pytest.mark.ros
ECHO = [sys.executable, str(Path(__file__).parent / "helpers" / "echo_nodes.py")]


def test_predict_grasps_service_round_trip(launch, ros_client):
    server = launch(ECHO)
    client = ros_client.service(PredictGrasps, "/test/predict_grasps")
    state = np.random.default_rng(0).normal(0.1, 0.01, (2048, 3))
    req = PredictGrasps.Request(policy="compact", seed=7, has_previous=True)
    req.state = arrays_to_cloud(state, "base_link", 1)
    req.goal = arrays_to_cloud(state[:1000], "base_link", 1)
    req.previous = vector_to_grasp([0, 0, 0, 0.25, 0.02])
    resp = ros_client.call(client, req)
    assert resp.success, resp.message
    assert resp.message == "2048 1000 compact 7" and resp.done and resp.inference_time == 0.5
    got = np.array([grasp_to_vector(g) for g in resp.grasps])
    np.testing.assert_allclose(got[:, :3], np.repeat([state.astype(np.float32).mean(0)], 3, 0),
                               atol=1e-6)
    np.testing.assert_allclose(got[:, 3:], [[0.25, 0.001], [0.25, 0.002], [0.25, 0.003]])
    # A malformed cloud gets success=false with the reason, and the server keeps serving.
    bad = PredictGrasps.Request()
    bad.state = arrays_to_cloud(state, "base_link", 1)
    bad.state.is_bigendian = True
    resp = ros_client.call(client, bad)
    assert not resp.success and "big-endian" in resp.message
    assert ros_client.call(client, req).success
    assert server.alive()


def test_execute_grasp_action_round_trip(launch, ros_client):
    launch(ECHO)
    client = ros_client.action(ExecuteGrasp, "/test/execute_grasp")
    phases = []
    goal = ExecuteGrasp.Goal(grasp=vector_to_grasp([0.0, 0.0, 0.1, 0.0, 0.025]), speed_scale=0.5)
    handle, result = ros_client.run_action(
        client, goal, feedback=lambda fb: phases.append((fb.feedback.phase, fb.feedback.progress)))
    assert handle.accepted
    assert result.result.success and result.result.message == "width 0.025"
    assert result.result.duration == 0.5
    ros_client.wait_for(lambda: len(phases) == 6, 5.0, "all feedback")
    assert [p for p, _ in phases] == ["approach", "descend", "squeeze", "hold", "release",
                                      "retreat"]
    assert phases[-1][1] == pytest.approx(1.0)


def test_node_process_stops_cleanly_on_sigint(launch, ros_client):
    proc = launch(ECHO)
    ros_client.service(PredictGrasps, "/test/predict_grasps")
    assert proc.stop() == 0
