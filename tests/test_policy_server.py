"""policy_server in a real process: answers a client, rejects bad requests, keeps serving."""

import numpy as np
import pytest
from sensor_msgs.msg import PointField
from sculpt_msgs.srv import PredictGrasps
from visualization_msgs.msg import MarkerArray

from helpers.ros_harness import REPO, node_command
from sculpt_core.cell_config import load_cell
from sculpt_msgs_py.grasp import grasp_to_vector, vector_to_grasp
from sculpt_msgs_py.point_cloud2 import arrays_to_cloud, cloud_to_arrays
from sculpt_policy.normalizer import MinMaxNormalizer

from helpers.tiny import tiny_checkpoint as make_tiny_checkpoint

pytestmark = pytest.mark.ros


@pytest.fixture
def tiny_checkpoint(tmp_path):
    norm = MinMaxNormalizer([0.52, -0.08, 0.117, -1.57, 0.004, -1],
                            [0.68, 0.08, 0.2, 1.57, 0.08, 1])
    return make_tiny_checkpoint(tmp_path / "tiny", normalizer=norm)


def arrays_to_cloud_points(msg):
    return cloud_to_arrays(msg, with_rgb=False).xyz


def request(n=2048, frame="panda_link0", goal_frame=None, policy="", seed=3):
    rng = np.random.default_rng(0)
    cloud = (rng.normal(0, 0.02, (n, 3)) + [0.6, 0.0, 0.12])
    req = PredictGrasps.Request(policy=policy, seed=seed)
    req.state = arrays_to_cloud(cloud, frame, 1)
    req.goal = arrays_to_cloud(cloud[: max(n // 2, 1)], goal_frame or frame, 1)
    return req


def test_server_answers_rejects_bad_requests_and_keeps_serving(launch, ros_client,
                                                              tiny_checkpoint):
    server = launch(node_command(
        "policy_server", params=REPO / "config" / "policy_server.yaml",
        ros_args=["-p", f"policies:=['tiny={tiny_checkpoint}', 'heuristic=heuristic:radial']",
                  "-p", "default_policy:=tiny", "-p", "max_points:=100000"]))
    markers = []
    ros_client.node.create_subscription(MarkerArray, "/sculpt/planned_grasps",
                                        lambda m: markers.append(m), 1)
    client = ros_client.service(PredictGrasps, "/sculpt/predict_grasps", timeout=120)
    good = request()
    good.has_previous = True
    good.previous = vector_to_grasp([0.6, 0.0, 0.13, 0.2, 0.03])
    resp = ros_client.call(client, good)
    assert resp.success, resp.message
    assert resp.inference_time > 0 and len(resp.grasps) <= 4
    for g in resp.grasps:
        v = grasp_to_vector(g)
        assert 0.5 < v[0] < 0.7 and -np.pi / 2 <= v[3] < np.pi / 2 and 0 <= v[4] <= 0.09
    # Same seed, same answer.
    again = ros_client.call(client, good)
    assert [grasp_to_vector(g).tolist() for g in again.grasps] == \
        [grasp_to_vector(g).tolist() for g in resp.grasps]
    assert ros_client.call(client, request(policy="heuristic")).success

    nan_cloud = request()
    nan_cloud.state = arrays_to_cloud(np.full((500, 3), np.nan), "panda_link0", 1)
    huge = request()
    huge.state.width = 5_000_000
    truncated = request()
    truncated.goal.data = bytes(truncated.goal.data)[:100]
    wrong_type = request()
    wrong_type.state.fields[0].datatype = PointField.FLOAT64
    bad_prev = request()
    bad_prev.has_previous = True
    bad_prev.previous = vector_to_grasp([0.6, 0, 0.13, 0, 0.03])
    bad_prev.previous.x = float("nan")
    far = request()
    far_points = np.array(arrays_to_cloud_points(far.state))
    far_points[:10] = 1e20          # finite, absurd: the model would produce garbage
    far.state = arrays_to_cloud(far_points, "panda_link0", 1)
    dup = request()
    dup.state.fields = list(dup.state.fields) + [PointField(name="z", offset=0,
                                                            datatype=PointField.FLOAT32, count=1)]
    cases = [(request(n=10), "fewer than min_points"),
             (far, "max_coordinate"),
             (dup, "field 'z' more than once"),
             (request(goal_frame="camera_link"), "share one frame"),
             (request(frame="world"), "must be in 'panda_link0'"),
             (request(policy="act"), "unknown policy 'act'"),
             (nan_cloud, "0 finite points"),
             (huge, "more than max_points"),
             (truncated, "data holds"),
             (wrong_type, "datatype"),
             (bad_prev, "previous grasp")]
    for req, reason in cases:
        resp = ros_client.call(client, req)
        assert not resp.success and reason in resp.message, (reason, resp.message)
        assert ros_client.call(client, good).success          # still serving
    assert server.alive()
    ros_client.wait_for(lambda: markers, 5, "planned grasp markers")
    assert markers[-1].markers[0].action == 3      # DELETEALL, then one cube per grasp


def test_a_model_answering_nan_gets_a_refusal_not_a_dead_server(launch, ros_client):
    """A state with some points at 1e20 m (finite) makes the shipped compact policy predict NaN
    grasps. The server used to convert them outside its error handling and exit with status 1
    ("fatal: grasp vector has non-finite values"); it must answer success=false with the
    reason and keep serving. (max_coordinate is opened up so the request reaches the model.)"""
    server = launch(node_command(
        "policy_server", params=REPO / "config" / "policy_server.yaml",
        ros_args=["-p", "policies:=['compact=models/compact']", "-p", "default_policy:=compact",
                  "-p", "max_coordinate:=1.0e30", "-p", "warmup:=false"]))
    client = ros_client.service(PredictGrasps, "/sculpt/predict_grasps", timeout=120)
    good = request()
    assert ros_client.call(client, good).success
    far = request(seed=5)
    points = arrays_to_cloud_points(far.state).astype(np.float64)
    points[:50] *= 1e20
    far.state = arrays_to_cloud(points, "panda_link0", 1)
    resp = ros_client.call(client, far)
    assert not resp.success and "non-finite" in resp.message, resp.message
    again = ros_client.call(client, good)
    assert again.success, again.message
    assert again.policy_points == 512                      # the compact model's num_points
    for g in again.grasps:
        load_cell().workspace.check_grasp(grasp_to_vector(g))   # finite, inside every limit
    assert server.alive()
