"""policy_server: what it answers (sculpt_policy.service, without ROS) and the node in a real
process answering a client, refusing bad requests, publishing the planned grasps."""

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


def bad_requests():
    """(request, the reason its answer must name) for every kind of bad request."""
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
    return [(request(n=10), "fewer than min_points"),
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


def test_the_service_refuses_bad_requests_and_any_grasp_outside_the_workspace(tiny_checkpoint):
    """sculpt_policy.service, what policy_server answers with, without ROS: every bad request
    is refused naming why; a model answering NaN (the compact policy on a state with points at
    1e20 m) is refused, not a dead server; the counts /diagnostics reports."""
    from sculpt_core.diagnostics import ERROR, OK, WARN
    from sculpt_policy.registry import make_predictor
    from sculpt_policy.service import PolicyService, ServerParameters
    cell = load_cell()
    predictors = {name: make_predictor(spec, cell=cell) for name, spec in (
        ("tiny", str(tiny_checkpoint)), ("heuristic", "heuristic:radial"),
        ("compact", "models/compact?sampler=ddim&steps=1&consensus=1"))}
    logged = []
    service = PolicyService(predictors, ServerParameters(default_policy="tiny",
                                                         max_points=100_000),
                            cell.workspace, cell.base_frame, logged.append, logged.append)
    good = request()
    good.has_previous = True
    good.previous = vector_to_grasp([0.6, 0.0, 0.13, 0.2, 0.03])
    response = PredictGrasps.Response()
    grasps = service.answer(good, response)
    assert response.success, response.message
    assert response.inference_time > 0 and len(response.grasps) == len(grasps) <= 4
    for g in response.grasps:
        cell.workspace.check_grasp(grasp_to_vector(g))
    again = PredictGrasps.Response()
    service.answer(good, again)                             # same seed, same answer
    assert [grasp_to_vector(g).tolist() for g in again.grasps] == \
        [grasp_to_vector(g).tolist() for g in response.grasps]
    for req, reason in bad_requests():
        response = PredictGrasps.Response()
        assert service.answer(req, response) is None
        assert not response.success and reason in response.message, (reason, response.message)
    assert {s.name: s.level for s in service.statuses("policy_server", "cpu")} == {
        "policy_server: policies": OK, "policy_server: latency": OK,
        "policy_server: requests": WARN}
    # The model answers NaN: refused with the reason (max_coordinate opened up so the request
    # reaches it), counted as a failure or a refusal, never raised.
    opened = PolicyService(predictors, ServerParameters(max_coordinate=1.0e30), cell.workspace,
                           cell.base_frame, logged.append, logged.append)
    far = request(policy="compact", seed=5)
    points = arrays_to_cloud_points(far.state).astype(np.float64)
    points[:50] *= 1e20
    far.state = arrays_to_cloud(points, "panda_link0", 1)
    response = PredictGrasps.Response()
    assert opened.answer(far, response) is None
    assert not response.success and "non-finite" in response.message, response.message
    response = PredictGrasps.Response()
    assert opened.answer(request(policy="compact"), response) is not None
    assert response.success and response.policy_points == 512    # the compact model's points
    ping = PredictGrasps.Response()
    assert service.answer(PredictGrasps.Request(), ping) is None and not ping.success
    assert "ping" in ping.message
    assert ERROR not in {s.level for s in service.statuses("policy_server", "cpu")}


@pytest.mark.ros
def test_the_server_answers_refuses_and_keeps_serving(launch, ros_client, tiny_checkpoint):
    server = launch(node_command(
        "policy_server", params=REPO / "config" / "policy_server.yaml",
        ros_args=["-p", f"policies:=['tiny={tiny_checkpoint}', 'heuristic=heuristic:radial']",
                  "-p", "default_policy:=tiny", "-p", "max_points:=100000"]))
    markers = []
    ros_client.node.create_subscription(MarkerArray, "/sculpt/planned_grasps",
                                        lambda m: markers.append(m), 1)
    client = ros_client.service(PredictGrasps, "/sculpt/predict_grasps", timeout=120)
    good = request()
    resp = ros_client.call(client, good)
    assert resp.success and resp.policy_points == 128, resp.message
    assert ros_client.call(client, request(policy="heuristic")).success
    for req, reason in bad_requests()[:3]:
        resp = ros_client.call(client, req)
        assert not resp.success and reason in resp.message, (reason, resp.message)
    assert ros_client.call(client, good).success             # still serving
    assert server.alive()
    ros_client.wait_for(lambda: markers, 5, "planned grasp markers")
    assert markers[-1].markers[0].action == 3      # DELETEALL, then one cube per grasp
