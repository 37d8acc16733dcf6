"""Property-based fuzzing (hypothesis) of the PointCloud2 codec and of every service and
action request: each bad input gets a clear error and the node keeps serving, checked by a
good request afterwards. Node tests share one server per test across all examples."""
import array
import math
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from action_msgs.msg import GoalStatus
from hypothesis import HealthCheck, example, given, settings, strategies as st
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import PointCloud2, PointField
from sculpt_msgs.action import ExecuteGrasp, Sculpt
from sculpt_msgs.msg import Grasp
from sculpt_msgs.srv import CaptureCloud, PredictGrasps

from helpers.cell_graph import CONFIG, HEURISTIC, cell_variant, launch_graph, sculpt
from helpers.ros_harness import SMOKE_CLAY, node_command
from sculpt_msgs_py.grasp import grasp_to_vector, vector_to_grasp
from sculpt_msgs_py.point_cloud2 import (arrays_to_cloud, checked_xyz, cloud_to_arrays,
                                         ns_to_stamp)
from sculpt_core.cell_config import load_cell
from sculpt_policy.synthetic import synthetic_clouds
from sculpt_core.motion import GraspRejected, plan_grasp

pytestmark = pytest.mark.fault
NODE_EXAMPLES = settings(max_examples=30, deadline=None,
                         suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                HealthCheck.too_slow])
U32 = 2**32 - 1
FIELD_NAMES = ["x", "y", "z", "rgb", "intensity"]


def raw_grasp(values) -> Grasp:
    """A Grasp message holding any floats (vector_to_grasp refuses non-finite ones)."""
    return Grasp(**{k: float(v) for k, v in zip(("x", "y", "z", "yaw", "width"), values)})


@st.composite
def arbitrary_clouds(draw):
    """Any PointCloud2 the message type allows: fields of any type/offset/count, any declared
    size (up to 4e9 x 4e9), any step, endianness and data."""
    names = draw(st.permutations(FIELD_NAMES))[:draw(st.integers(0, 5))]
    msg = PointCloud2()
    msg.header.frame_id = draw(st.sampled_from(["panda_link0", "", "cam1_depth_optical_frame"]))
    msg.fields = [PointField(name=n, offset=draw(st.integers(0, 64)),
                             datatype=draw(st.integers(0, 9)), count=draw(st.integers(0, 3)))
                  for n in names]
    msg.is_bigendian = draw(st.booleans())
    msg.point_step = draw(st.integers(0, 64))
    msg.width = draw(st.one_of(st.integers(0, 64), st.integers(0, U32)))
    msg.height = draw(st.one_of(st.integers(0, 4), st.integers(0, U32)))
    msg.row_step = draw(st.one_of(st.just((msg.point_step * msg.width) & U32),
                                  st.integers(0, U32)))
    msg.data = array.array("B", draw(st.binary(max_size=4096)))
    return msg


@st.composite
def clouds_with_holes(draw):
    """Well-formed clouds (with or without colour, organised or not) with NaN/inf points."""
    n = draw(st.integers(0, 300))
    rng = np.random.default_rng(draw(st.integers(0, 2**31)))
    xyz = rng.normal(size=(n, 3)).astype(np.float32)
    bad = rng.random((n, 3)) < draw(st.floats(0, 1))
    xyz[bad] = rng.choice([np.nan, np.inf, -np.inf], size=int(bad.sum()))
    rgb = rng.integers(0, 256, (n, 3), dtype=np.uint8) if draw(st.booleans()) else None
    width = n if n == 0 or n % 4 else draw(st.sampled_from([n, 4]))
    return xyz, rgb, arrays_to_cloud(xyz, "cam", 7, rgb=rgb, organized_width=width)


# --- the codec, in this process ---------------------------------------------------------
@given(arbitrary_clouds())
@settings(max_examples=500, deadline=None)
def test_codec_decodes_or_raises_a_clear_value_error(msg):
    try:
        out = cloud_to_arrays(msg)
    except ValueError as exc:
        assert len(str(exc)) > 10
        return
    assert out.xyz.ndim == 2 and out.xyz.shape[1] == 3 and np.isfinite(out.xyz).all()
    assert len(out.xyz) <= msg.width * msg.height


@given(clouds_with_holes())
@settings(max_examples=200, deadline=None)
def test_codec_keeps_exactly_the_finite_points(case):
    xyz, rgb, msg = case
    keep = np.isfinite(xyz).all(axis=1)
    out = cloud_to_arrays(msg)
    np.testing.assert_array_equal(out.xyz, xyz[keep])
    if rgb is not None:
        np.testing.assert_array_equal(out.rgb, rgb[keep])


def test_five_million_point_cloud_decodes_and_is_refused_by_size_limits():
    rng = np.random.default_rng(0)
    xyz = rng.random((5_000_000, 3), dtype=np.float32)
    msg = arrays_to_cloud(xyz, "panda_link0", 1)
    assert len(cloud_to_arrays(msg, with_rgb=False).xyz) == 5_000_000
    with pytest.raises(ValueError, match="5000000 points, more than max_points=200000"):
        checked_xyz(msg, "state", 64, 200_000)


# --- policy_server ----------------------------------------------------------------------
def good_request(policy="", seed=1):
    """A clay block on the stage and a longer, narrower goal (grasps inside the workspace)."""
    state, goal = synthetic_clouds(seed)
    req = PredictGrasps.Request(policy=policy, seed=seed)
    req.state = arrays_to_cloud(state, "panda_link0", 1)
    req.goal = arrays_to_cloud(goal, "panda_link0", 1)
    return req


def _truncate(msg, data):
    msg.data = msg.data[:data.draw(st.integers(0, max(len(msg.data) - 1, 0)))]


def _shift_offset(msg, data):
    msg.fields[data.draw(st.integers(0, len(msg.fields) - 1))].offset = \
        data.draw(st.integers(13, 4000))


def _retype(msg, data):
    msg.fields[data.draw(st.integers(0, 2))].datatype = data.draw(st.sampled_from([1, 2, 5, 8, 0,
                                                                                   9]))


def _huge(msg, data):
    msg.width, msg.height = data.draw(st.integers(10**6, U32)), data.draw(st.integers(1, U32))


def _non_finite(msg, data):
    xyz = cloud_to_arrays(msg, with_rgb=False).xyz
    xyz[:data.draw(st.integers(len(xyz) - 10, len(xyz)))] = data.draw(
        st.sampled_from([np.nan, np.inf, -np.inf]))
    new = arrays_to_cloud(xyz, msg.header.frame_id, 1)
    msg.data, msg.width, msg.row_step = new.data, new.width, new.row_step


def _empty(msg, data):
    msg.data, msg.width, msg.height = array.array("B"), 0, data.draw(st.integers(0, 1))


def _frame(msg, data):
    msg.header.frame_id = data.draw(st.sampled_from(["", "camera_link", "world"]))


CLOUD_MUTATIONS = [_truncate, _shift_offset, _retype, _huge, _non_finite, _empty, _frame]


def test_policy_server_fuzzed_requests_clear_errors_then_serves(launch, ros_client):
    server = launch(node_command("policy_server", params=CONFIG / "policy_server.yaml",
                                 ros_args=HEURISTIC))
    client = ros_client.service(PredictGrasps, "/sculpt/predict_grasps", timeout=120)
    outcomes = {}

    @NODE_EXAMPLES
    @given(st.data())
    def fuzz(data):
        req = good_request()
        what = data.draw(st.sampled_from(["state", "goal", "previous", "policy"]))
        if what in ("state", "goal"):
            mutate = data.draw(st.sampled_from(CLOUD_MUTATIONS))
            mutate(getattr(req, what), data)
            what = f"{what}:{mutate.__name__[1:]}"
        elif what == "previous":
            req.has_previous = True
            req.previous = raw_grasp([data.draw(st.sampled_from([math.nan, math.inf]))] * 5)
        else:
            req.policy = data.draw(st.text(min_size=1, max_size=20))
        resp = ros_client.call(client, req, timeout=30)
        if resp.success:      # a mutation that left the request valid: a valid answer
            assert all(np.isfinite(grasp_to_vector(g)).all() for g in resp.grasps)
        else:
            assert resp.message
        outcomes.setdefault(what, set()).add(resp.message[:70])

    fuzz()
    # Five million points, for real over DDS (80 MB): refused by max_points, before decoding.
    huge = good_request()
    huge.state = arrays_to_cloud(np.random.default_rng(0).random((5_000_000, 3)),
                                 "panda_link0", 1)
    resp = ros_client.call(client, huge, timeout=120)
    assert not resp.success and "more than max_points" in resp.message
    resp = ros_client.call(client, good_request())
    assert resp.success and len(resp.grasps) >= 1
    assert server.alive()
    print("\n[fuzz policy_server] " + "; ".join(f"{k} -> {sorted(v)}"
                                               for k, v in sorted(outcomes.items())))


# --- gripper_driver ---------------------------------------------------------------------
def test_gripper_driver_fuzzed_goals_refused_with_the_limit_then_executes(launch, ros_client,
                                                                          tmp_path):
    launch(node_command("fake_hardware", params=CONFIG / "fake_hardware.yaml",
                        ros_args=[*SMOKE_CLAY, "-p", "time_scale:=0.0",
                                  "-p", "camera_rate:=0.5"]))
    # No hold: each valid goal runs its whole plan without the squeeze's 1 s wait.
    quick = cell_variant(tmp_path, workspace={"hold_time": 0.0})
    launch(node_command("gripper_driver", params=CONFIG / "gripper_driver.yaml",
                        ros_args=["-p", f"cell_config:={quick}"]))
    client = ros_client.action(ExecuteGrasp, "/sculpt/execute_grasp", timeout=60)
    cell = load_cell("cell.yaml")
    limits = cell.workspace
    anything = st.floats(allow_nan=True, allow_infinity=True, width=32)
    near = [st.floats(lo - 0.02, hi + 0.02) for lo, hi in
            (limits.x, limits.y, limits.z, limits.yaw, limits.width)]
    inside = [st.floats(lo, hi) for lo, hi in
              (limits.x, limits.y, limits.z, limits.yaw, limits.width)]
    grasps = st.one_of(st.tuples(*[st.one_of(anything, n) for n in near]),    # mostly bad
                       st.tuples(*near),                        # around the limits, both sides
                       st.tuples(*inside))                      # valid
    counts = {"executed": 0, "refused": 0}
    centre = tuple(sum(pair) / 2 for pair in
                   (limits.x, limits.y, limits.z, limits.yaw, limits.width))
    below_x = (limits.x[0] - 0.01, *centre[1:])

    @NODE_EXAMPLES
    @given(grasps, st.one_of(anything, st.floats(-0.5, 1.5), st.floats(0.1, 1.0)))
    @example(centre, 0.5)                 # both sides every run, whatever the draws give
    @example(below_x, 0.5)
    def fuzz(grasp, speed):
        goal = ExecuteGrasp.Goal(grasp=raw_grasp(grasp), speed_scale=float(speed))
        handle, res = ros_client.run_action(client, goal, timeout=60)
        try:
            plan_grasp(grasp_to_vector(goal.grasp), cell, goal.speed_scale)
            valid = True
        except GraspRejected:
            valid = False
        assert handle.accepted
        assert res.result.success == valid, res.result.message
        if not valid:
            assert "rejected" in res.result.message
        counts["executed" if valid else "refused"] += 1

    fuzz()
    assert counts["executed"] and counts["refused"]           # both sides were exercised
    _, res = ros_client.run_action(client, ExecuteGrasp.Goal(
        grasp=vector_to_grasp([0.6, 0.0, 0.13, 0.3, 0.03]), speed_scale=1.0))
    assert res.result.success
    print(f"\n[fuzz gripper_driver] {counts}")


# --- cloud_fusion (camera topics and the capture service) -------------------------------
def test_cloud_fusion_fuzzed_camera_clouds_and_captures_then_fuses(launch, ros_client):
    helper = Path(__file__).parent / "helpers" / "camera_publisher.py"
    # 2 Hz: at 10 Hz four VGA streams keep cloud_fusion at ~100 % of a core on these 2 cores
    # (the ingest issue), and the 80 MB cloud below then waited for minutes.
    launch([sys.executable, str(helper), "--rate", "2"])
    node = launch(node_command("cloud_fusion", params=CONFIG / "cloud_fusion.yaml",
                               ros_args=["-p", "max_capture_timeout:=3.0",
                                         "-p", "camera_timeout:=3.0"]))
    capture = ros_client.service(CaptureCloud, "/sculpt/capture", timeout=60)
    pub = ros_client.node.create_publisher(PointCloud2, "/cam4/cam4/depth/color/points",
                                           qos_profile_sensor_data)
    # The 80 MB cloud goes out reliably (a reliable writer matches the best-effort reader): with
    # four 10 Hz camera streams filling the shared-memory segments, best-effort lost it for
    # tens of seconds on loaded cores.
    reliable = ros_client.node.create_publisher(
        PointCloud2, "/cam4/cam4/depth/color/points",
        QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE))
    time.sleep(1.0)
    # Five million points (80 MB: sent until seen), dropped by the size limit.
    huge = arrays_to_cloud(np.random.default_rng(0).random((5_000_000, 3)),
                           "cam4_depth_optical_frame", 1)
    deadline = time.monotonic() + 60
    while "max_input_points" not in node.output() and time.monotonic() < deadline:
        reliable.publish(huge)
        time.sleep(2.0)
    assert "5000000 points declared, more than max_input_points" in node.output()

    @NODE_EXAMPLES
    @given(arbitrary_clouds())
    def fuzz(msg):
        msg.header.frame_id = "cam4_depth_optical_frame"      # past the frame check
        pub.publish(msg)
        time.sleep(0.02)

    fuzz()
    # Bad capture requests: a bounded answer for each.
    now = ros_client.node.get_clock().now().nanoseconds
    for not_before, timeout in [(now + 3_600 * 10**9, 1e9), (now, -1.0), (now, math.nan),
                                (now, math.inf)]:
        t0 = time.monotonic()
        resp = ros_client.call(capture, CaptureCloud.Request(not_before=ns_to_stamp(not_before),
                                                            timeout=timeout), timeout=60)
        assert time.monotonic() - t0 < 15
        assert resp.success or resp.message
    resp = ros_client.call(capture, CaptureCloud.Request(
        not_before=ns_to_stamp(ros_client.node.get_clock().now().nanoseconds), timeout=5.0),
        timeout=30)
    assert resp.success and len(cloud_to_arrays(resp.cloud).xyz) == 2048, resp.message
    assert node.alive()


# --- sculpt_loop ------------------------------------------------------------------------
def test_sculpt_loop_bad_goals_abort_with_a_reason_then_sculpts(launch, ros_client):
    launch_graph(launch, ["-p", "camera_rate:=2.0"])
    client = ros_client.action(Sculpt, "/sculpt/sculpt", timeout=120)
    rng = np.random.default_rng(0)
    cloud = rng.normal(0, 0.02, (2048, 3)) + [0.6, 0.0, 0.12]
    nan_cloud = np.full((2048, 3), np.nan)
    truncated = arrays_to_cloud(cloud, "panda_link0", 1)
    truncated.data = truncated.data[:100]
    huge = arrays_to_cloud(cloud, "panda_link0", 1)
    huge.width = U32
    cases = {
        "no goal": (PointCloud2(), ""), "unknown name": (PointCloud2(), "pyramid"),
        "all NaN": (arrays_to_cloud(nan_cloud, "panda_link0", 1), ""),
        "wrong frame": (arrays_to_cloud(cloud, "camera_link", 1), ""),
        "truncated": (truncated, ""), "huge width": (huge, ""),
        "too few points": (arrays_to_cloud(cloud[:5], "panda_link0", 1), ""),
    }
    for what, (goal_cloud, name) in cases.items():
        handle, res = ros_client.run_action(
            client, Sculpt.Goal(goal=goal_cloud, goal_name=name, max_grasps=1), timeout=60)
        assert res.status == GoalStatus.STATUS_ABORTED and res.result.message, what
        print(f"\n[fuzz sculpt_loop] {what} -> {res.result.message}")
    result, _ = sculpt(ros_client, "x", 1)
    assert result.success
